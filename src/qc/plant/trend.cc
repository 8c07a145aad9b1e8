#include "qc/plant/trend.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <iomanip>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <sstream>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "reports/csv.h"
#include "reports/index_html.h"
#include "reports/trend_charts.h"

namespace lensqc::qc {
namespace fs = std::filesystem;
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The criteria every check has: the figures table's trend figures that are history columns
// (each with the tolerance option that is its upper limit); the lens-level ones follow from
// the rows' figures_json.
std::vector<const FigureSpec*> CoreCriteria() {
  std::vector<const FigureSpec*> out;
  for (const FigureSpec* f : FiguresOffered(kInTrend))
    if (f->Offered(kInHistoryColumn)) out.push_back(f);
  return out;
}

bool IsDate(const std::string& s) {
  if (s.size() != 10 || s[4] != '-' || s[7] != '-') return false;
  for (size_t i : {0, 1, 2, 3, 5, 6, 8, 9})
    if (!std::isdigit(static_cast<unsigned char>(s[i]))) return false;
  const int year = std::stoi(s.substr(0, 4)), month = std::stoi(s.substr(5, 2)),
            day = std::stoi(s.substr(8, 2));
  if (month < 1 || month > 12 || day < 1) return false;
  static constexpr int kDays[] = {31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31};
  const bool leap = (year % 4 == 0 && year % 100 != 0) || year % 400 == 0;
  return day <= kDays[month - 1] + (month == 2 && leap ? 1 : 0);
}

bool IsUrl(const std::string& location) { return location.find("://") != std::string::npos; }

// A database URL as it may be shown: no user information (MaskedLocation), no query (it may
// carry a password).
std::string ShownLocation(const std::string& location) {
  if (!IsUrl(location)) return location;
  std::string s = location.substr(0, location.find('?'));
  const size_t from = s.find("://") + 3;
  const size_t at = s.rfind('@', std::min(s.find('/', from), s.size()) - 1);
  if (at != std::string::npos && at >= from) s.replace(from, at - from, "***");
  return s;
}

std::string DayOf(const HistoryRecord& r) {
  const std::string day = r.started_utc.substr(0, 10);
  return IsDate(day) ? day : "(no date)";
}

bool Checked(const HistoryRecord& r) { return r.verdict != Verdict::kError; }

// A design is its geometry: the same surface in another file (another station's copy, a CAD
// export a second later with another timestamp in its header) is the same design, a revised
// surface under the same name another one. Rows from before the geometry hash (schema 5) are
// known by their file's hash; a design that could not be read by its path.
std::string DesignKey(const HistoryRecord& r) {
  if (!r.design_geometry_sha256.empty()) return "geometry " + r.design_geometry_sha256;
  return r.key.design_sha256.empty() ? "path " + r.design_path : r.key.design_sha256;
}

// Each design named by the path of its latest check without the folders all of them share
// (".../in/s1/design.step" and ".../in/t1/design.step" read "s1/design.step" and
// "t1/design.step"); two designs under the same name get the start of their hash added.
std::map<std::string, std::string> DesignLabels(const std::vector<const HistoryRecord*>& rows) {
  std::map<std::string, std::string> path_of;  // design key -> path of its latest check
  for (const HistoryRecord* r : rows) path_of[DesignKey(*r)] = r->design_path;
  std::vector<fs::path> common;
  bool first = true;
  for (const auto& [key, p] : path_of) {
    std::vector<fs::path> parts;
    for (const fs::path& part : fs::path(p).parent_path()) parts.push_back(part);
    if (first) common = parts;
    size_t k = 0;
    while (k < common.size() && k < parts.size() && common[k] == parts[k]) ++k;
    common.resize(k);
    first = false;
  }
  std::map<std::string, std::string> labels;
  std::map<std::string, int> uses;
  for (const auto& [key, p] : path_of) {
    fs::path label;
    size_t i = 0;
    for (const fs::path& part : fs::path(p))
      if (i++ >= common.size()) label /= part;
    labels[key] = p.empty()       ? "(none)"
                  : label.empty() ? fs::path(p).filename().string()
                                  : label.string();
    ++uses[labels[key]];
  }
  for (auto& [key, label] : labels)
    if (uses[label] > 1 && key.rfind("path ", 0) != 0)
      label += " (" + key.substr(key.rfind(' ') + 1, 8) + ")";
  return labels;
}

std::string GroupOf(const HistoryRecord& r,
                    TrendGrouping by,
                    const std::map<std::string, std::string>& design_labels) {
  const auto none = [](const std::string& s) { return s.empty() ? std::string("(none)") : s; };
  switch (by) {
    case TrendGrouping::kDesign:
      return design_labels.at(DesignKey(r));
    case TrendGrouping::kStation:
      return none(r.station);
    case TrendGrouping::kGenerator:
      return none(r.generator);
    case TrendGrouping::kDay:
      return DayOf(r);
  }
  return "(none)";
}

// `name` as a piece of a file name: letters, digits, '.', '-' and '_' (others become '_'), at
// most 40 characters, never "." or "..". Group names and figure names come from the database,
// whose rows another program may have written: they never choose a path.
std::string SafeName(const std::string& name) {
  std::string s;
  for (char c : name) {
    const bool ok = std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-' || c == '_';
    s += ok ? c : '_';
    if (s.size() >= 40) break;
  }
  if (s.empty() || s.find_first_not_of('.') == std::string::npos) s = "_" + s;
  return s;
}

std::string Slug(size_t index, const std::string& name) {
  std::ostringstream out;
  out << "g" << std::setw(2) << std::setfill('0') << index << "-" << SafeName(name);
  return out.str();
}

// One selected lens: its row and the parsed JSON columns.
struct Lens {
  const HistoryRecord* row = nullptr;
  std::optional<Decision> decision;  // the latest disposition of its check, if any
  nlohmann::json figures, options;
  std::string group, day;
};

double Figure(const Lens& l, const std::string& criterion) {
  for (const FigureSpec* f : CoreCriteria())
    if (criterion == f->name) return l.row->figures.Get(f->name);
  const auto it = l.figures.find(criterion);
  return it != l.figures.end() && it->is_number() ? it->get<double>() : kNaN;
}

// The upper tolerance of a criterion in a lens's options; NaN where none (off, or a figure
// without a fixed tolerance).
double UpperTolerance(const Lens& l, const std::string& criterion) {
  for (const FigureSpec* f : CoreCriteria()) {
    if (criterion != f->name || f->tolerance.empty()) continue;
    const auto it = l.options.find(std::string(f->tolerance));
    return it != l.options.end() && it->is_number() ? it->get<double>() : kNaN;
  }
  return kNaN;
}

TrendSeries MakeSeries(const std::string& criterion,
                       const std::vector<const Lens*>& lenses,
                       size_t min_n) {
  TrendSeries s;
  s.criterion = criterion;
  bool first = true;
  double usl = kNaN;
  for (const Lens* l : lenses) {
    const double v = Figure(*l, criterion);
    if (!Checked(*l->row) || !std::isfinite(v)) continue;
    s.values.push_back(v);
    s.lens_ids.push_back(l->row->key.lens_id);
    s.days.push_back(l->day);
    const double t = UpperTolerance(*l, criterion);
    if (first)
      usl = t;
    else if (!(t == usl || (std::isnan(t) && std::isnan(usl))))
      s.tolerances_differ = true;
    first = false;
  }
  if (!s.tolerances_differ) s.spec.usl = usl;
  s.chart = spc::MakeIndividualsChart(s.values);
  s.capability = spc::ComputeCapability(s.values, s.spec, min_n);
  return s;
}

void Count(TrendGroup& g, Verdict v) {
  ++g.lenses;
  switch (v) {
    case Verdict::kPass:
      ++g.pass;
      break;
    case Verdict::kFail:
      ++g.fail;
      break;
    case Verdict::kIndeterminate:
      ++g.indeterminate;
      break;
    case Verdict::kError:
      ++g.error;
      break;
  }
}

// The latest row of each lens (lens id and the two files' hashes) within the dates, in the
// order the rows were recorded.
std::vector<Lens> SelectLenses(const std::vector<HistoryRecord>& rows,
                               const TrendOptions& options,
                               TrendResult& result) {
  std::map<std::tuple<std::string, std::string, std::string>, size_t> latest;
  for (size_t i = 0; i < rows.size(); ++i)
    latest[{rows[i].key.lens_id, rows[i].key.design_sha256, rows[i].key.measured_sha256}] = i;
  std::vector<Lens> lenses;
  for (size_t i = 0; i < rows.size(); ++i) {
    const HistoryRecord& r = rows[i];
    if (latest[{r.key.lens_id, r.key.design_sha256, r.key.measured_sha256}] != i) {
      ++result.rows_superseded;
      continue;
    }
    Lens l;
    l.row = &r;
    l.day = DayOf(r);
    if (!options.since.empty() && !(l.day >= options.since && l.day != "(no date)")) continue;
    if (!options.until.empty() && !(l.day <= options.until && l.day != "(no date)")) continue;
    l.figures = nlohmann::json::parse(r.figures_json, nullptr, false);
    if (!l.figures.is_object()) l.figures = nlohmann::json::object();
    l.options = nlohmann::json::parse(r.options_json, nullptr, false);
    if (!l.options.is_object()) l.options = nlohmann::json::object();
    lenses.push_back(std::move(l));
  }
  return lenses;
}

std::vector<std::string> Criteria(const std::vector<Lens>& lenses) {
  std::vector<std::string> names;
  for (const FigureSpec* f : CoreCriteria()) names.emplace_back(f->name);
  for (const Lens& l : lenses)
    for (const auto& [name, value] : l.figures.items())
      if (std::find(names.begin(), names.end(), name) == names.end()) names.push_back(name);
  return names;
}

void CountDaysAndReasons(const std::vector<Lens>& lenses, TrendResult& result) {
  std::map<std::string, TrendDay> days;
  std::map<std::pair<std::string, Verdict>, size_t> reasons;
  for (const Lens& l : lenses) {
    TrendDay& d = days[l.day];
    d.day = l.day;
    switch (l.row->verdict) {
      case Verdict::kPass:
        ++d.pass;
        break;
      case Verdict::kFail:
        ++d.fail;
        break;
      case Verdict::kIndeterminate:
        ++d.indeterminate;
        break;
      case Verdict::kError:
        ++d.error;
        break;
    }
    for (const std::string& reason : ReasonCategories(*l.row))
      ++reasons[{reason, l.row->verdict}];
    const bool pass_after =
        l.decision ? *l.decision == Decision::kAccept : l.row->verdict == Verdict::kPass;
    d.pass_after_disposition += pass_after;
    result.pass += l.row->verdict == Verdict::kPass;
    result.pass_after_disposition += pass_after;
    result.dispositions_applied += l.decision.has_value();
  }
  for (auto& [day, d] : days) result.days.push_back(d);
  for (const auto& [key, n] : reasons) result.reasons.push_back({key.first, key.second, n});
  // Fails first (what a supervisor acts on), then the lenses that could not be decided, then the
  // ones that could not be checked; the most frequent first within each (issue 33.5).
  auto rank = [](Verdict verdict) {
    return verdict == Verdict::kFail ? 0 : verdict == Verdict::kIndeterminate ? 1
                                     : verdict == Verdict::kError         ? 2
                                                                          : 3;
  };
  std::stable_sort(result.reasons.begin(), result.reasons.end(),
                   [&](const TrendReason& a, const TrendReason& b) {
                     if (rank(a.verdict) != rank(b.verdict)) return rank(a.verdict) < rank(b.verdict);
                     return a.lenses > b.lenses;
                   });
}

}  // namespace

std::string TrendCoreCriteria() {
  std::string out;
  for (const FigureSpec* f : CoreCriteria())
    out += (out.empty() ? "" : ", ") + std::string(f->name);
  return out;
}

const char* ToString(TrendGrouping g) {
  switch (g) {
    case TrendGrouping::kDesign:
      return "design";
    case TrendGrouping::kStation:
      return "station";
    case TrendGrouping::kGenerator:
      return "generator";
    case TrendGrouping::kDay:
      return "day";
  }
  return "design";
}

TrendGrouping ParseTrendGrouping(const std::string& text, const std::string& label) {
  for (TrendGrouping g : {TrendGrouping::kDesign, TrendGrouping::kStation,
                          TrendGrouping::kGenerator, TrendGrouping::kDay})
    if (text == ToString(g)) return g;
  throw InvalidInputError(
      Str(label, ": '", Excerpt(text), "' is not one of design, station, generator, day"));
}

void TrendOptions::Validate() const {
  if (db.empty()) throw InvalidInputError("--db: no history given");
  if (out_dir.empty()) throw InvalidInputError("--out: no output folder given");
  for (const auto& [date, name] : {std::pair{&since, "--since"}, std::pair{&until, "--until"}})
    if (!date->empty() && !IsDate(*date))
      throw InvalidInputError(
          Str(name, ": '", Excerpt(*date), "' is not a date YYYY-MM-DD (UTC, e.g. 2026-12-15)"));
  if (!since.empty() && !until.empty() && since > until)
    throw InvalidInputError(Str("--since ", since, " is after --until ", until));
  if (min_capability_n < 2)
    throw InvalidInputError("trend: the least lenses for capability must be at least 2");
  if (chart_width_px < 400 || chart_width_px > 4096 || chart_height_px < 300 ||
      chart_height_px > 4096)
    throw InvalidInputError("trend: chart size outside 400..4096 x 300..4096 px");
}

std::vector<std::string> ReasonCategories(const HistoryRecord& row) {
  std::vector<std::string> out;
  if (row.verdict == Verdict::kPass) return out;
  // The reason's parts, split at "; " outside parentheses.
  std::vector<std::string> parts(1);
  int depth = 0;
  for (size_t i = 0; i < row.reason.size(); ++i) {
    const char c = row.reason[i];
    depth += c == '(' ? 1 : c == ')' ? -1 : 0;
    if (depth <= 0 && c == ';' && i + 1 < row.reason.size() && row.reason[i + 1] == ' ') {
      parts.emplace_back();
      ++i;
      depth = 0;
      continue;
    }
    parts.back() += c;
  }
  for (const std::string& part : parts) {
    // Parenthesised details and numbers go (they differ from lens to lens), and so do paths.
    std::string plain;
    depth = 0;
    for (char c : part) {
      if (c == '(')
        ++depth;
      else if (c == ')')
        depth = std::max(0, depth - 1);
      else if (depth == 0)
        plain += c;
    }
    std::istringstream words(plain);
    std::string word, text;
    while (words >> word) {
      if (word.find('/') != std::string::npos) word = word.back() == ':' ? "FILE:" : "FILE";
      // A word that starts as a number loses the number ("12.3", "80%", "-0.5mm"); names
      // with digits ("j4", "zernike_rms_um") stay.
      const auto digit = [&](size_t i) {
        return i < word.size() && std::isdigit(static_cast<unsigned char>(word[i]));
      };
      std::string kept = word;
      if (digit(0) || ((word[0] == '-' || word[0] == '+' || word[0] == '.') && digit(1))) {
        size_t k = 0;
        while (k < word.size() && (digit(k) || (word[k] != '\0' && std::strchr(".+-eE", word[k]))))
          ++k;
        kept = word.substr(k);
        if (kept.find_first_not_of("%:,.;") == std::string::npos) kept.clear();
      }
      if (!kept.empty()) text += (text.empty() ? "" : " ") + kept;
    }
    while (!text.empty() && (text.back() == ':' || text.back() == ',' || text.back() == ' '))
      text.pop_back();
    if (text.size() > 80) text = Excerpt(text, 77);
    if (text.empty())
      text = row.verdict == Verdict::kError ? "could not be checked" : "(no reason)";
    if (std::find(out.begin(), out.end(), text) == out.end()) out.push_back(text);
  }
  return out;
}

TrendResult ComputeTrend(const std::vector<HistoryRecord>& rows, const TrendOptions& options,
                         const std::vector<Disposition>& dispositions) {
  options.Validate();
  TrendResult result;
  result.rows_read = rows.size();
  std::vector<Lens> lenses = SelectLenses(rows, options, result);
  std::map<long long, Decision> decided;  // check row -> its latest disposition
  for (const Disposition& d : dispositions) decided[d.check_id] = d.decision;
  for (Lens& l : lenses)
    if (const auto it = decided.find(l.row->row_id); it != decided.end()) l.decision = it->second;
  if (lenses.empty())
    throw InvalidInputError(Str("the history ", ShownLocation(options.db), " has no checks",
                                options.since.empty() ? "" : " from --since " + options.since,
                                options.until.empty() ? "" : " to --until " + options.until,
                                rows.empty() ? "" : Str(" (", rows.size(), " rows in all)")));
  result.lenses = lenses.size();
  std::vector<const HistoryRecord*> selected;
  for (const Lens& l : lenses) selected.push_back(l.row);
  const auto design_labels = DesignLabels(selected);
  std::map<std::string, std::vector<const Lens*>> by_group;
  std::vector<const Lens*> all;
  for (Lens& l : lenses) {
    l.group = GroupOf(*l.row, options.by, design_labels);
    by_group[l.group].push_back(&l);
    all.push_back(&l);
  }
  const std::vector<std::string> criteria = Criteria(lenses);
  std::vector<std::pair<std::string, std::vector<const Lens*>>> groups = {{"all", all}};
  for (auto& [name, members] : by_group) groups.emplace_back(name, members);
  for (size_t gi = 0; gi < groups.size(); ++gi) {
    TrendGroup g;
    g.name = groups[gi].first;
    g.slug = Slug(gi, g.name);
    for (const Lens* l : groups[gi].second) Count(g, l->row->verdict);
    for (const std::string& criterion : criteria) {
      TrendSeries s = MakeSeries(criterion, groups[gi].second, options.min_capability_n);
      if (!s.values.empty()) g.series.push_back(std::move(s));
    }
    result.groups.push_back(std::move(g));
  }
  CountDaysAndReasons(lenses, result);
  return result;
}

namespace {

using reports::CsvNumber;

std::string UnitOf(const std::string& criterion) {
  const auto ends = [&](const char* suffix) {
    const std::string s = suffix;
    return criterion.size() > s.size() &&
           criterion.compare(criterion.size() - s.size(), s.size(), s) == 0;
  };
  if (ends("_um")) return "um";
  if (ends("_dpt")) return "D";
  if (ends("_mm")) return "mm";
  if (ends("_deg")) return "deg";
  return "";
}

// What a capability row of the page says besides its figures.
std::string CapabilityNote(const TrendSeries& s, size_t min_n) {
  if (!s.capability.enough) return Str("fewer than ", min_n, " lenses: no capability");
  if (s.tolerances_differ) return "the lenses' tolerances differ: no indices";
  if (!s.spec.Any()) return "no tolerance: no indices";
  if (!s.spec.TwoSided()) return "upper limit only: Cp and Pp do not apply";
  return "";
}

std::string CapabilityCsv(const TrendResult& result) {
  std::ostringstream csv;
  csv << "group,criterion,n,mean,s,cp,cpk,pp,ppk\n";
  for (const TrendGroup& g : result.groups)
    for (const TrendSeries& s : g.series) {
      const spc::Capability& c = s.capability;
      // Below the least count the row gives n, mean and s (issue 33.3: a first day's lenses
      // still say where they lie), but no index of a capability study.
      const auto index = [&](double v) { return c.enough ? CsvNumber(v) : std::string(); };
      csv << reports::CsvField(g.name) << "," << reports::CsvField(s.criterion) << "," << c.n
          << "," << CsvNumber(c.mean) << "," << CsvNumber(c.s) << "," << index(c.cp) << ","
          << index(c.cpk) << "," << index(c.pp) << "," << index(c.ppk) << "\n";
    }
  return csv.str();
}

std::string Html(double v) {
  if (!std::isfinite(v)) return "";
  std::ostringstream out;
  out << std::setprecision(4) << v;
  return out.str();
}

void HtmlCapabilityTable(std::ostream& h, const TrendResult& result, const TrendOptions& options) {
  using reports::HtmlEscape;
  h << "<h2 id=\"capability\">Capability</h2>\n<p>Within &sigma; = MR&#772;/1.128 for Cp and Cpk, "
       "the overall sample s for Pp and Ppk; from "
    << options.min_capability_n
    << " lenses on (n, mean and s for any count). Also in <a href=\"capability.csv\">"
       "capability.csv</a>.</p>\n"
       "<table id=\"capability-table\"><tr><th>group</th><th>criterion</th><th>n</th>"
       "<th>mean</th><th>s</th><th>tolerance</th><th>Cp</th><th>Cpk</th><th>Pp</th><th>Ppk</th>"
       "<th>note</th></tr>\n";
  for (const TrendGroup& g : result.groups)
    for (const TrendSeries& s : g.series) {
      const spc::Capability& c = s.capability;
      const auto f = [&](double v) { return c.enough ? Html(v) : std::string(); };
      const std::string tol = std::isfinite(s.spec.usl) ? "&le; " + Html(s.spec.usl) : "";
      h << "<tr><td>" << HtmlEscape(g.name) << "</td><td>" << HtmlEscape(s.criterion) << "</td><td>"
        << c.n << "</td><td>" << Html(c.mean) << "</td><td>" << Html(c.s) << "</td><td>" << tol
        << "</td><td>" << f(c.cp) << "</td><td>" << f(c.cpk) << "</td><td>" << f(c.pp)
        << "</td><td>" << f(c.ppk) << "</td><td>"
        << HtmlEscape(CapabilityNote(s, options.min_capability_n)) << "</td></tr>\n";
    }
  h << "</table>\n";
}

// The width trend.html shows a control chart at (its PNG is chart_width_px wide).
constexpr int kChartShownPx = 450;

// An image map over a control chart as shown: a circle per point whose hover title names its
// lens, day and value (issue 33.5), so a point that breaks a rule can be traced to its lens.
std::string PointTitles(const TrendSeries& s, const std::string& map, const TrendOptions& options) {
  using reports::HtmlEscape;
  const double k = static_cast<double>(kChartShownPx) / options.chart_width_px;
  std::ostringstream h;
  h << "<map name=\"" << HtmlEscape(map) << "\">";
  for (size_t i = 0; i < s.chart_points_px.size() && i < s.values.size(); ++i) {
    const std::string title = Str(i < s.lens_ids.size() ? s.lens_ids[i] : std::string("?"), " (",
                                  i < s.days.size() ? s.days[i] : std::string(), "): ",
                                  s.criterion, " ", Html(s.values[i]));
    h << "<area shape=\"circle\" coords=\"" << std::lround(k * s.chart_points_px[i].first) << ","
      << std::lround(k * s.chart_points_px[i].second) << ",5\" href=\"" << HtmlEscape(s.chart_file)
      << "\" title=\"" << HtmlEscape(title) << "\" alt=\"" << HtmlEscape(title) << "\">";
  }
  h << "</map>";
  return h.str();
}

void HtmlGroups(std::ostream& h, const TrendResult& result, const TrendOptions& options) {
  using reports::HtmlEscape;
  for (const TrendGroup& g : result.groups) {
    h << "<h2 id=\"" << HtmlEscape(g.slug) << "\">"
      << (g.name == "all" ? std::string("All lenses")
                          : Str(ToString(options.by), " ", HtmlEscape(g.name)))
      << "</h2>\n<p>" << g.lenses << " lenses: " << g.pass << " pass, " << g.fail << " fail, "
      << g.indeterminate << " indeterminate, " << g.error << " could not be checked.</p>\n"
      << "<div class=\"charts\">\n";
    for (const TrendSeries& s : g.series) {
      if (s.chart_file.empty()) continue;
      const size_t breaks = s.chart.RuleBreaks();
      const std::string map = Str("points-", g.slug, "-", &s - g.series.data());
      h << "<figure><a href=\"" << HtmlEscape(s.chart_file) << "\"><img src=\""
        << HtmlEscape(s.chart_file) << "\" alt=\"" << HtmlEscape(s.criterion)
        << " control chart\" width=\"" << kChartShownPx << "\" usemap=\"#" << HtmlEscape(map)
        << "\"></a>" << PointTitles(s, map, options) << "<figcaption>" << HtmlEscape(s.criterion) << ": n "
        << s.values.size() << ", mean " << Html(s.chart.centre) << ", UCL " << Html(s.chart.ucl)
        << ", LCL " << Html(s.chart.lcl)
        << (breaks ? Str(", <b class=\"break\">", breaks, " rule breaks</b>") : std::string())
        << (reports::ChartNote(s.chart).empty() ? "" : "; " + HtmlEscape(reports::ChartNote(s.chart)))
        << "</figcaption></figure>\n";
    }
    h << "</div>\n";
  }
}

std::string TrendHtml(const TrendResult& result, const TrendOptions& options) {
  using reports::HtmlEscape;
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n"
       "<title>lensqc trend</title>\n<style>\n"
       "body{font-family:sans-serif;margin:1.5em;color:#222}\n"
       "table{border-collapse:collapse;font-size:90%}td,th{border:1px solid #ccc;padding:2px 6px;"
       "text-align:right}td:first-child,td:nth-child(2),th{text-align:left}\n"
       ".charts{display:flex;flex-wrap:wrap;gap:12px}figure{margin:0}figcaption{font-size:85%}\n"
       "td:last-child{text-align:left}.break{color:#c00}\n</style></head><body>\n<h1>lensqc "
       "trend</h1>\n<p>History "
    << HtmlEscape(ShownLocation(options.db)) << ": " << result.rows_read << " rows, "
    << result.lenses << " lenses selected";
  if (!options.since.empty()) h << " from " << HtmlEscape(options.since);
  if (!options.until.empty()) h << " to " << HtmlEscape(options.until);
  h << " (a lens checked again with the same files counts once, by its latest check; "
    << result.rows_superseded << " earlier rows left out). Grouped by " << ToString(options.by)
    << ". Written by lensqc " LENSQC_VERSION " at " << UtcNowIso()
    << ".</p>\n<p>Control charts: individuals (I) and moving range (MR) of each criterion in "
       "check order; centre line, control limits mean &plusmn; 2.66&middot;MR&#772; and MR UCL "
       "3.267&middot;MR&#772; (dashed), the tolerance where the checks' options carry one "
       "(orange); red points break a rule (beyond 3&sigma;, or the 8th and later of a run on one "
       "side of the centre line).</p>\n<ul>\n<li><a href=\"#yield\">Yield and reasons</a></li>\n"
       "<li><a href=\"#capability\">Capability</a></li>\n";
  for (const TrendGroup& g : result.groups)
    h << "<li><a href=\"#" << HtmlEscape(g.slug) << "\">" << HtmlEscape(g.name) << "</a> ("
      << g.lenses << " lenses)</li>\n";
  h << "</ul>\n<h2 id=\"yield\">Yield per day and reasons</h2>\n<p><img src=\"yield.png\" "
       "alt=\"yield per day\" width=\"900\"></p>\n<table id=\"days\"><tr><th>day</th><th>lenses"
       "</th><th>pass</th><th>fail</th><th>indeterminate</th><th>error</th><th>yield</th>"
       "<th>yield after disposition</th></tr>\n";
  for (const TrendDay& d : result.days) {
    const size_t n = d.pass + d.fail + d.indeterminate + d.error;
    h << "<tr><td>" << HtmlEscape(d.day) << "</td><td>" << n << "</td><td>" << d.pass << "</td><td>"
      << d.fail << "</td><td>" << d.indeterminate << "</td><td>" << d.error << "</td><td>"
      << Html(100.0 * d.pass / n) << " %</td><td>" << Html(100.0 * d.pass_after_disposition / n)
      << " %</td></tr>\n";
  }
  h << "</table>\n<table id=\"reasons\"><tr><th>reason</th><th>verdict</th><th>lenses</th></tr>\n";
  for (const TrendReason& r : result.reasons)
    h << "<tr><td>" << HtmlEscape(r.reason) << "</td><td>" << ToString(r.verdict) << "</td><td>" << r.lenses
      << "</td></tr>\n";
  h << "</table>\n";
  HtmlCapabilityTable(h, result, options);
  HtmlGroups(h, result, options);
  h << "</body></html>\n";
  return h.str();
}

}  // namespace

// The charts (control charts and the yield chart) drawn into `dir`; chart_file names stay
// relative to the output folder ("charts/...").
void DrawCharts(TrendResult& result, const TrendOptions& options, const fs::path& dir) {
  result.charts_written = 0;
  for (TrendGroup& g : result.groups)
    for (TrendSeries& s : g.series) {
      reports::ControlChartPlot plot;
      plot.title =
          Str(s.criterion, "   ",
              g.name == "all" ? std::string("all lenses") : Str(ToString(options.by), " ", g.name));
      plot.unit = UnitOf(s.criterion);
      plot.chart = s.chart;
      plot.usl = s.spec.usl;
      plot.lsl = s.spec.lsl;
      plot.first_label = s.days.front();
      plot.last_label = s.days.back();
      // A figure name that is not a plain file name gets its series number: two such names
      // could otherwise become the same file.
      const std::string name = SafeName(s.criterion);
      const std::string file = Str(g.slug, "-", name,
                                   name == s.criterion ? "" : Str("-", &s - g.series.data()), ".png");
      s.chart_file = "charts/" + file;
      s.chart_points_px.clear();
      for (const reports::ChartPointPx& at : reports::WriteControlChartPng(
               plot, options.chart_width_px, options.chart_height_px, dir / file))
        s.chart_points_px.emplace_back(at.x, at.y);
      ++result.charts_written;
    }
  reports::YieldChart yield;
  for (const TrendDay& d : result.days)
    yield.days.push_back({d.day, d.pass, d.indeterminate, d.fail, d.error});
  for (const TrendReason& r : result.reasons)
    yield.reasons.push_back({r.reason, r.verdict, r.lenses});
  reports::WriteYieldChartPng(yield, 1000, 580, dir / "yield.png");
}

void WriteTrend(TrendResult& result, const TrendOptions& options) {
  const fs::path& out = options.out_dir;
  EnsureDirectory(out);
  RemoveStaleTemporaries(out);
  // The charts are drawn into a staging folder and put in place only when every one is written
  // (issue 33.3): a run that fails (a full disk, a kill) leaves the last run's outputs and no
  // half of a new one. A killed run's staging folder is removed here.
  const fs::path staging = out / ".charts.staging", old = out / ".charts.old";
  std::error_code ec;
  fs::remove_all(staging, ec);
  fs::remove_all(old, ec);
  EnsureDirectory(staging);
  try {
    DrawCharts(result, options, staging);
  } catch (...) {
    fs::remove_all(staging, ec);
    throw;
  }
  try {
    fs::rename(staging / "yield.png", out / "yield.png");
    if (fs::exists(out / "charts")) fs::rename(out / "charts", old);
    fs::rename(staging, out / "charts");
  } catch (const fs::filesystem_error& e) {
    fs::remove_all(staging, ec);
    throw IoError(Str(out.string(), ": cannot put the charts in place: ", e.code().message()));
  }
  fs::remove_all(old, ec);
  SyncFolder(out);
  result.yield_png = out / "yield.png";
  result.capability_csv = out / "capability.csv";
  WriteFileAtomically(result.capability_csv, CapabilityCsv(result));
  // Last: the page that links everything else.
  result.html = out / "trend.html";
  WriteFileAtomically(result.html, TrendHtml(result, options));
}

TrendResult RunTrend(const TrendOptions& options) {
  options.Validate();
  std::error_code ec;
  // Another scheme would be taken for a file name, and printed whole.
  if (IsUrl(options.db) && !IsDatabaseUrl(options.db))
    throw InvalidInputError(Str("--db ", ShownLocation(options.db), ": not a history (an SQLite "
                                "file, or a postgresql:// or postgres:// URL)"));
  if (!IsUrl(options.db)) {
    // History would create a missing database: a typo must not become an empty history.
    if (!fs::exists(options.db, ec))
      throw IoError(Str("--db ", options.db, ": no such history database"));
    if (!fs::is_regular_file(options.db, ec))
      throw IoError(Str("--db ", options.db, ": not a file"));
    // SQLite would take an empty file for an empty database and write a table into it.
    if (fs::file_size(options.db, ec) == 0)
      throw IoError(Str("--db ", options.db, ": an empty file, not a history database"));
    for (const char* name : {"capability.csv", "trend.html", "yield.png"})
      if (SameFile(options.out_dir / name, options.db))
        throw InvalidInputError(Str("--out ", options.out_dir.string(), ": ", name,
                                    " would replace the history --db ", options.db));
  }
  std::vector<HistoryRecord> rows;
  std::vector<Disposition> dispositions;
  try {
    HistoryOptions read_only;
    read_only.read_only = true;  // a reader never writes its input (issue 27.7)
    const History history(options.db, read_only);
    rows = history.All();
    dispositions = history.Dispositions();
  } catch (const IoError& e) {
    // The history's message names the file; say which option gave it.
    throw IoError(IsUrl(options.db) ? e.what() : Str("--db ", e.what()));
  }
  TrendResult result = ComputeTrend(rows, options, dispositions);
  WriteTrend(result, options);
  return result;
}

}  // namespace lensqc::qc
