#include "qc/plant/batch.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <exception>
#include <fstream>
#include <iterator>
#include <iomanip>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <thread>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/text_lines.h"
#include "core/parallel.h"
#include "core/text.h"
#include "core/timer.h"
#include "metrology/triangulate.h"
#include "qc/check/check_stages.h"
#include "qc/check/job_stage.h"
#include "qc/plant/pair.h"
#include "qc/lens/json_io.h"
#include "qc/check/options.h"
#include "qc/plant/station.h"
#include "qc/check/verdict_text.h"
#include "render/render_session.h"
#include "reports/csv.h"
#include "reports/index_html.h"
#include "reports/page.h"

namespace lensqc::qc {
namespace {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Splits one CSV line into fields (RFC 4180 quoting within the line). Throws InvalidInputError.
std::vector<std::string> SplitCsvLine(const std::string& line, const std::string& path, long n) {
  std::vector<std::string> fields;
  std::string field;
  bool quoted = false, was_quoted = false;
  for (size_t i = 0; i < line.size(); ++i) {
    const char c = line[i];
    if (quoted) {
      if (c == '"' && i + 1 < line.size() && line[i + 1] == '"') field += '"', ++i;
      else if (c == '"') quoted = false;
      else field += c;
    } else if (c == '"') {
      if (!field.empty() && !was_quoted)
        throw InvalidInputError(AtLine(path, n, "a quote inside an unquoted field"));
      quoted = was_quoted = true;
    } else if (c == ',') {
      fields.push_back(field);
      field.clear();
      was_quoted = false;
    } else {
      field += c;
    }
  }
  if (quoted) throw InvalidInputError(AtLine(path, n, "unterminated quoted field"));
  fields.push_back(field);
  // Surrounding blanks of unquoted fields are not part of the value.
  for (std::string& f : fields) {
    const auto b = f.find_first_not_of(" \t");
    const auto e = f.find_last_not_of(" \t");
    f = b == std::string::npos ? "" : f.substr(b, e - b + 1);
  }
  return fields;
}



using reports::CsvField;
using reports::CsvNumber;

// A lens's deviation map read back from its deviations.csv (so that skipped lenses and a common
// scale need no re-check): design-frame points and deviations, outliers as NaN.
struct MapData {
  Mesh mesh;
  std::vector<double> values;
};

std::optional<MapData> ReadMap(const fs::path& csv) {
  std::ifstream in(csv);
  if (!in) return std::nullopt;
  std::string line;
  if (!std::getline(in, line)) return std::nullopt;
  const std::vector<std::string> header = SplitCsvLine(line, csv.string(), 1);
  auto col = [&](const std::string& name) {
    const auto it = std::find(header.begin(), header.end(), name);
    return it == header.end() ? -1 : static_cast<int>(it - header.begin());
  };
  const int cx = col("x_design_mm"), cy = col("y_design_mm"), cz = col("z_design_mm"),
            cd = col("deviation_um"), co = col("outlier");
  if (cx < 0 || cy < 0 || cz < 0 || cd < 0 || co < 0) return std::nullopt;
  PointSet pts;
  std::vector<double> values;
  long n = 1;
  while (std::getline(in, line)) {
    ++n;
    const std::vector<std::string> f = SplitCsvLine(line, csv.string(), n);
    if (f.size() != header.size()) return std::nullopt;
    auto num = [&](int i) { return f[i].empty() ? kNaN : std::strtod(f[i].c_str(), nullptr); };
    const double d = num(cd);
    if (!std::isfinite(d)) continue;
    pts.points.emplace_back(num(cx), num(cy), num(cz));
    values.push_back(num(co) != 0 ? kNaN : d);
  }
  if (pts.size() < 3) return std::nullopt;
  MapData m;
  try {
    m.mesh = metrology::Triangulate(pts);
  } catch (const InvalidInputError&) {
    return std::nullopt;
  }
  m.values = std::move(values);
  return m;
}

}  // namespace

std::string OptionsForHistory(const CheckOptions& o) {
  nlohmann::json j = nlohmann::json::parse(CheckOptionsJson(o));
  j.erase("design");
  j.erase("measured");
  j.erase("lens_id");
  // The thread counts do not change a figure: the same lens checked with other --jobs is the
  // same check.
  j.erase("guess_threads");
  j.erase("exact_threads");
  // max_memory_mb stays: it changes no figure of a check, but it may refuse the lens, and a
  // refusal is a row a later run reuses like any other; another limit is another check.
  // Who and where neither: the same lens checked at two stations is the same check.
  for (const char* who : {"station", "operator", "job", "generator"}) j.erase(who);
  // A file an option names (fixture, reference points, the other surface, a job file) is part of
  // the check by its contents, not only its path: the same path with other contents is another
  // check, and an older result must not be reused for it.
  CheckOptions fields = o;  // the table reaches a field through a non-const reference
  for (const OptionSpec& spec : CheckOptionTable()) {
    const auto* path_of = std::get_if<std::filesystem::path& (*)(CheckOptions&)>(&spec.field);
    if (path_of == nullptr || !j.contains(spec.name)) continue;
    const std::filesystem::path& path = (*path_of)(fields);
    if (path.empty()) continue;
    j[std::string(spec.name) + "_sha256"] = HashOrEmpty(path);
  }
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::string OptionsHash(const std::string& lensqc_version, const std::string& options_json) {
  return Sha256Hex(lensqc_version + "\n" + options_json);
}

void ValidateLensId(const std::string& id) {
  const char* rule =
      "a lens id becomes a folder name: use 1 to 64 letters, digits, '.', '_' or '-', starting "
      "with a letter or digit";
  if (id.empty()) throw InvalidInputError(Str("empty lens id (", rule, ")"));
  if (id.size() > 64)
    throw InvalidInputError(Str("lens id '", id.substr(0, 64), "...' is too long (", rule, ")"));
  if (!std::isalnum(static_cast<unsigned char>(id[0])))
    throw InvalidInputError(Str("lens id '", id, "' is not a safe folder name (", rule, ")"));
  for (char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '_' || c == '-'))
      throw InvalidInputError(Str("lens id '", id, "' contains '", c == '\t' ? std::string("\\t") : std::string(1, c),
                                  "', which is not safe in a folder name (", rule, ")"));
}

const std::vector<ManifestFileColumn>& ManifestFileColumns() {
  static const std::vector<ManifestFileColumn> columns = {
      {"lens_id", "1 to 64 letters, digits, '.', '_' or '-', starting with a letter or digit",
       "the lens: its output folder OUT/lenses/<lens_id>/ and its id in the history"},
      {"design", "a file path (STEP, IGES or SDF sag grid)",
       "the lens's design, relative to the manifest's folder unless absolute"},
      {"measured", "a file path (.xyz, .csv or .ply)",
       "the lens's measured points, relative to the manifest's folder unless absolute"},
  };
  return columns;
}

std::vector<std::string> ManifestColumns() {
  std::vector<std::string> columns;
  for (const ManifestFileColumn& c : ManifestFileColumns()) columns.emplace_back(c.name);
  for (const OptionSpec& o : CheckOptionTable())
    if (o.places & kManifest) columns.emplace_back(o.name);
  return columns;
}

namespace {

bool IsManifestFileColumn(std::string_view name) {
  for (const ManifestFileColumn& c : ManifestFileColumns())
    if (c.name == name) return true;
  return false;
}

// The manifest's header: the column of each required field and the option of every other.
struct ManifestHeader {
  size_t size = 0;
  std::map<std::string, size_t> required;           // lens_id, design, measured -> column
  std::vector<std::pair<size_t, const OptionSpec*>> options;  // column -> option
  std::vector<std::string> names;                    // as written
};

ManifestHeader ReadManifestHeader(const std::vector<std::string>& fields, const std::string& path,
                                  long n) {
  ManifestHeader h;
  h.size = fields.size();
  h.names = fields;
  std::map<std::string, size_t> seen;  // canonical name -> column
  for (size_t i = 0; i < fields.size(); ++i) {
    const std::string& name = fields[i];
    std::string canonical = name;
    const OptionSpec* option = nullptr;
    if (!IsManifestFileColumn(name)) {
      option = FindOption(name);
      if (!option || !(option->places & kManifest)) {
        std::string known;
        for (const std::string& k : ManifestColumns()) known += (known.empty() ? "" : ", ") + k;
        throw InvalidInputError(
            AtLine(path, n, Str("unknown column '", name, "' (known: ", known, ")")));
      }
      canonical = std::string(option->name);
    }
    if (const auto [it, fresh] = seen.emplace(canonical, i); !fresh)
      throw InvalidInputError(AtLine(
          path, n, fields[it->second] == name
                       ? Str("column '", name, "' appears twice")
                       : Str("columns '", fields[it->second], "' and '", name, "' both set ",
                             canonical)));
    if (option) h.options.emplace_back(i, option);
    else h.required[name] = i;
  }
  for (const ManifestFileColumn& c : ManifestFileColumns())
    if (!h.required.count(std::string(c.name)))
      throw InvalidInputError(AtLine(path, n, Str("missing required column '", c.name, "'")));
  return h;
}

// One lens line of the manifest; its option cells are checked here, so that a bad value names
// the manifest line and column.
ManifestEntry ReadManifestEntry(const ManifestHeader& h, const std::vector<std::string>& fields,
                                const std::string& path, long n, const fs::path& base) {
  if (fields.size() != h.size)
    throw InvalidInputError(AtLine(path, n, Str(fields.size(), " fields, but the header has ",
                                                h.size)));
  auto get = [&](const char* name) { return fields[h.required.at(name)]; };
  ManifestEntry e;
  e.line = n;
  e.lens_id = get("lens_id");
  try {
    ValidateLensId(e.lens_id);
  } catch (const InvalidInputError& err) {
    throw InvalidInputError(AtLine(path, n, err.what()));
  }
  for (const char* required : {"design", "measured"})
    if (get(required).empty())
      throw InvalidInputError(
          AtLine(path, n, Str("empty '", required, "' for lens '", e.lens_id, "'")));
  e.design = fs::path(get("design")).is_absolute() ? fs::path(get("design")) : base / get("design");
  e.measured =
      fs::path(get("measured")).is_absolute() ? fs::path(get("measured")) : base / get("measured");
  CheckOptions scratch;
  for (const auto& [column, option] : h.options) {
    const std::string& cell = fields[column];
    if (cell.empty()) continue;
    // A file named in a cell (fixture, reference points) is found where design and measured
    // are: beside the manifest when its path is relative.
    const std::string value = option->value_name == "FILE" && !fs::path(cell).is_absolute()
                                  ? (base / cell).string()
                                  : cell;
    SetOptionFromText(scratch, *option, value, AtLine(path, n, "column " + h.names[column]));
    e.options[std::string(option->name)] = value;
  }
  return e;
}

}  // namespace

std::vector<ManifestEntry> ReadManifest(const fs::path& csv_path) {
  std::error_code ec;
  if (fs::is_directory(csv_path, ec))
    throw IoError(csv_path.string() + ": is a folder, not a manifest (use --folder for a layout)");
  std::ifstream in(csv_path, std::ios::binary);
  if (!in) throw IoError(csv_path.string() + ": cannot open manifest");
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw IoError(csv_path.string() + ": read error");
  const std::string path = csv_path.string();
  const fs::path base = csv_path.has_parent_path() ? csv_path.parent_path() : fs::path(".");
  std::optional<ManifestHeader> header;
  std::vector<ManifestEntry> entries;
  std::map<std::string, long> seen;  // lower-case id -> line
  TextLines lines(data);  // skips a UTF-8 BOM; CR, LF and CRLF end lines
  std::string_view text;
  while (lines.Next(&text)) {
    const long n = lines.number();
    const std::string line(text);
    const size_t first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    const std::vector<std::string> fields = SplitCsvLine(line, path, n);
    if (!header) {
      header = ReadManifestHeader(fields, path, n);
      continue;
    }
    ManifestEntry e = ReadManifestEntry(*header, fields, path, n, base);
    const auto [it, fresh] = seen.emplace(AsciiLower(e.lens_id), n);
    if (!fresh)
      throw InvalidInputError(AtLine(path, n, Str("duplicate lens id '", e.lens_id,
                                                  "' (first at line ", it->second, ")")));
    entries.push_back(std::move(e));
  }
  if (!header) throw InvalidInputError(path + ": empty manifest (no header line)");
  if (entries.empty()) throw InvalidInputError(path + ": the manifest lists no lenses");
  return entries;
}

std::vector<ManifestEntry> ReadLensFolder(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw IoError(dir.string() + ": not a folder");
  std::vector<fs::path> folders;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_directory()) folders.push_back(e.path());
  if (ec) throw IoError(dir.string() + ": cannot list: " + ec.message());
  std::sort(folders.begin(), folders.end());
  std::vector<ManifestEntry> entries;
  std::map<std::string, std::string> seen;
  for (const fs::path& f : folders) {
    ManifestEntry e;
    e.lens_id = f.filename().string();
    if (e.lens_id.rfind('.', 0) == 0) continue;  // hidden folders are not lenses
    try {
      ValidateLensId(e.lens_id);
    } catch (const InvalidInputError& err) {
      throw InvalidInputError(f.string() + ": " + err.what());
    }
    if (!seen.emplace(AsciiLower(e.lens_id), e.lens_id).second)
      throw InvalidInputError(Str(f.string(), ": lens id differs from '", seen[AsciiLower(e.lens_id)],
                                  "' only in case"));
    // The candidates of one file in groups of preference: two of one group are ambiguous; a
    // later group is only taken when no earlier one is there, and the warning gives `rule`.
    auto pick = [&](const std::vector<std::vector<std::string>>& groups, const char* rule) {
      std::optional<fs::path> chosen;
      for (const std::vector<std::string>& names : groups) {
        std::vector<fs::path> found;
        for (const std::string& name : names)
          if (fs::exists(f / name, ec)) found.push_back(f / name);
        if (found.size() > 1)
          throw InvalidInputError(Str(f.string(), ": several candidate files (",
                                      found[0].filename().string(), ", ",
                                      found[1].filename().string(), "): keep one"));
        if (found.empty()) continue;
        if (!chosen) {
          chosen = found.front();
        } else {
          LogWarning(f.string(), ": ", chosen->filename().string(), " and ",
                     found.front().filename().string(), " both present: using ",
                     chosen->filename().string(), " (", rule, ")");
        }
      }
      return chosen ? *chosen : f / groups.front().front();
    };
    // STEP before IGES: STEP states its length unit and carries the exact B-rep; IGES is the
    // older exchange format of the same surface.
    e.design = pick({{"design.step", "design.stp"}, {"design.iges", "design.igs"}},
                    "STEP before IGES: it states its length unit and carries the exact B-rep");
    e.measured = pick({{"measured.xyz", "measured.csv", "measured.ply"}}, "");
    entries.push_back(std::move(e));
  }
  if (entries.empty()) throw InvalidInputError(dir.string() + ": no lens folders in it");
  return entries;
}

// A lens's job file (issue 30: its manifest cell, else the command line's --job-file) sets what
// the command line left at its defaults; the lens's cells, applied next, override it.
void ApplyEntryJob(const ManifestEntry& e, CheckOptions& o) {
  const auto cell = [&](const char* name) {
    const auto it = e.options.find(name);
    return it == e.options.end() ? std::optional<std::string>() : it->second;
  };
  const std::filesystem::path job = cell("job_file") ? fs::path(*cell("job_file")) : o.job_file;
  if (job.empty()) return;
  const char eye = cell("eye") ? EyeLetter(*cell("eye"), Str("lens ", e.lens_id, ": eye"))
                               : EyeOf(o);
  ApplyJobFile(job, eye, o, /*only_defaults=*/true);
}

CheckOptions OptionsForEntry(const ManifestEntry& e, const CheckOptions& defaults) {
  CheckOptions o = defaults;
  ApplyEntryJob(e, o);
  o.lens_id = e.lens_id;
  o.design_path = e.design;
  o.measured_path = e.measured;
  for (const auto& [name, text] : e.options) {
    const OptionSpec* option = FindOption(name);
    if (!option) throw InvalidInputError(Str("lens ", e.lens_id, ": unknown option '", name, "'"));
    SetOptionFromText(o, *option, text, Str("lens ", e.lens_id, ": ", name));
  }
  return o;
}

void BatchOptions::Validate() const {
  if (out_dir.empty()) throw InvalidInputError("batch: no output folder given (--out DIR)");
  if (jobs < 0) throw InvalidInputError(Str("--jobs must be >= 0, got ", jobs));
  if (thumbnail_px < 16 || thumbnail_px > 1024)
    throw InvalidInputError(Str("--thumbnail-px must be in [16, 1024], got ", thumbnail_px));
}

const char* ToString(LensStatus s) {
  switch (s) {
    case LensStatus::kChecked: return "checked";
    case LensStatus::kSkipped: return "skipped (in history)";
    case LensStatus::kNotRun: return "not run";
  }
  return "not run";
}

int BatchResult::ExitCode() const {
  if (errors > 0 || not_run > 0) return 2;
  if (fail > 0 || indeterminate > 0) return 1;
  return 0;
}

namespace {

// The status as the summaries and the index show it.
std::string StatusText(const BatchLensResult& l) {
  if (l.older_result) return "skipped (older result reused)";
  return ToString(l.status);
}

// Before anything is written: no output of the batch may replace or lie over one of its inputs.
void RefuseOutputsOverInputs(const std::vector<ManifestEntry>& lenses, const BatchOptions& options,
                             const fs::path& db_path) {
  const fs::path& out = options.out_dir;
  if (!options.lens_folder.empty() && IsSameOrInside(out, options.lens_folder))
    throw InvalidInputError(Str("the output folder ", out.string(), " is the lens folder ",
                                options.lens_folder.string(),
                                " or inside it (a later run would read its outputs as a lens): "
                                "choose an output folder outside it"));
  std::vector<NamedInput> inputs = options.other_inputs;
  for (const ManifestEntry& e : lenses) {
    const std::string where = e.line > 0 ? Str(" (manifest line ", e.line, ")") : "";
    inputs.push_back({e.design, Str("design of lens '", e.lens_id, "'", where)});
    inputs.push_back({e.measured, Str("measurement of lens '", e.lens_id, "'", where)});
  }
  // The lens folders are this batch's: it replaces and removes files there.
  const fs::path lens_root = out / "lenses";
  for (const NamedInput& in : inputs)
    if (IsSameOrInside(in.path, lens_root))
      throw InvalidInputError(Str("the input ", in.given_as, " ", in.path.string(),
                                  " lies inside ", lens_root.string(),
                                  ", which this batch writes: choose another output folder"));
  std::vector<fs::path> outputs = {out / "summary.csv", out / "summary.json", out / "pairs.csv",
                                   out / "index.html"};
  if (!IsDatabaseUrl(db_path.string()))
    for (const char* suffix : {"", "-wal", "-shm", "-journal"})
      outputs.push_back(fs::path(db_path.string() + suffix));
  lensqc::RefuseOutputsOverInputs(outputs, inputs);
}

// summary.json's "pairs": each pair as its pair.json has it, with its folder (relative).
nlohmann::json PairsJson(const std::vector<PairResult>& pairs) {
  nlohmann::json j = nlohmann::json::array();
  for (const PairResult& p : pairs) {
    nlohmann::json pair = PairJson(p);
    pair["folder"] = PairFolder(p).string();
    j.push_back(std::move(pair));
  }
  return j;
}

void WriteSummaries(BatchResult& b, const BatchOptions& options) {
  // The lens-level figures (form language, reference points, placement) as further columns:
  // every name any lens has, in the order they first appear.
  std::vector<std::string> figure_names;
  std::vector<nlohmann::json> figures(b.lenses.size(), nlohmann::json::object());
  for (size_t i = 0; i < b.lenses.size(); ++i) {
    figures[i] = nlohmann::json::parse(b.lenses[i].record.figures_json, nullptr, false);
    if (!figures[i].is_object()) figures[i] = nlohmann::json::object();
    for (const auto& [name, value] : figures[i].items())
      if (std::find(figure_names.begin(), figure_names.end(), name) == figure_names.end())
        figure_names.push_back(name);
  }
  // The fixed figure columns: the figures table's kInSummary rows, in its order.
  const std::vector<const FigureSpec*> summary_figures = FiguresOffered(kInSummary);
  std::ostringstream csv;
  csv << "lens_id,status,verdict";
  for (const FigureSpec* f : summary_figures) csv << "," << f->name;
  csv << ",reason,design,measured,design_sha256,measured_sha256,folder,station,operator,job,"
         "generator,lensqc_version";
  for (const std::string& name : figure_names) csv << "," << CsvField(name);
  csv << "\n";
  size_t lens_index = 0;
  nlohmann::json lenses = nlohmann::json::array();
  for (const BatchLensResult& l : b.lenses) {
    const HistoryRecord& r = l.record;
    const bool ran = l.status != LensStatus::kNotRun;
    const std::string verdict = ran ? ToString(r.verdict) : "not run";
    const std::string folder = fs::relative(l.output_dir, options.out_dir).string();
    csv << CsvField(l.lens_id) << "," << CsvField(StatusText(l)) << "," << verdict;
    nlohmann::json lens = {{"lens_id", l.lens_id},
                           {"status", StatusText(l)},
                           {"verdict", verdict},
                           {"reason", r.reason}};
    // A lens not run has no figures (its counts are empty, not 0); a count is a whole number.
    for (const FigureSpec* f : summary_figures) {
      const double v = r.figures.Get(f->name);
      const bool count = f->kind == FigureKind::kCount;
      csv << "," << (!ran ? "" : count ? Str(static_cast<long long>(v)) : CsvNumber(v));
      lens[std::string(f->name)] = count ? nlohmann::json(static_cast<long long>(v)) : Num(v);
    }
    csv << "," << CsvField(r.reason) << "," << CsvField(r.design_path) << ","
        << CsvField(r.measured_path) << "," << r.key.design_sha256 << ","
        << r.key.measured_sha256 << "," << CsvField(folder) << "," << CsvField(r.station) << ","
        << CsvField(r.operator_name) << "," << CsvField(r.job) << "," << CsvField(r.generator)
        << "," << CsvField(r.lensqc_version);
    const nlohmann::json& f = figures[lens_index++];
    for (const std::string& name : figure_names)
      csv << "," << (f.contains(name) && f[name].is_number() ? CsvNumber(f[name].get<double>()) : "");
    csv << "\n";
    lens.update({{"started_utc", r.started_utc},
                 {"finished_utc", r.finished_utc},
                 {"lensqc_version", r.lensqc_version},
                 {"station", r.station},
                 {"operator", r.operator_name},
                 {"job", r.job},
                 {"generator", r.generator},
                 {"design", {{"path", r.design_path}, {"sha256", r.key.design_sha256}}},
                 {"measured", {{"path", r.measured_path}, {"sha256", r.key.measured_sha256}}},
                 {"folder", folder},
                 {"figures", figures[lens_index - 1]}});
    lenses.push_back(std::move(lens));
  }
  b.summary_csv = options.out_dir / "summary.csv";
  b.summary_json = options.out_dir / "summary.json";
  WriteFileAtomically(b.summary_csv, csv.str());
  b.pairs_csv = options.out_dir / "pairs.csv";
  WriteFileAtomically(b.pairs_csv, PairsCsv(b.pairs));
  const nlohmann::json j = {
      {"lensqc_version", LENSQC_VERSION},
      {"written_utc", UtcNowIso()},
      {"history", b.db_path.string()},
      {"counts",
       {{"total", b.lenses.size()},
        {"pass", b.pass},
        {"fail", b.fail},
        {"indeterminate", b.indeterminate},
        {"error", b.errors},
        {"checked", b.checked},
        {"skipped", b.skipped},
        {"not_run", b.not_run}}},
      {"stopped", b.stopped},
      {"reuse_older_results", b.reuse_older_results},
      {"jobs", b.jobs},
      {"designs_prepared", b.designs_prepared},
      {"check_seconds", b.check_seconds},
      {"lenses_per_minute", b.check_seconds > 0 ? Num(60.0 * b.checked / b.check_seconds) : nlohmann::json()},
      {"exit_code", b.ExitCode()},
      {"lenses", lenses},
      {"pairs", PairsJson(b.pairs)}};
  // Replace, not throw: ids and paths are the user's bytes and need not be valid UTF-8.
  WriteFileAtomically(b.summary_json,
                      j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
}

// The thumbnails' colour scale: one for the batch unless per_lens_scale (then each lens's own
// range is in its BatchLensResult).
struct ThumbnailScales {
  bool any = false;                // some lens has a thumbnail
  reports::ValueRange batch{0, 0};  // the batch's scale, deviation um
};

// Thumbnails of every lens with a deviations.csv, in parallel: on one scale for the batch (each
// lens's range, symmetric and at least +-PV tolerance / 2, joined) unless per_lens_scale.
ThumbnailScales WriteThumbnails(BatchResult& b, const BatchOptions& options, int jobs) {
  std::vector<std::optional<MapData>> maps(b.lenses.size());
  std::vector<reports::ValueRange> ranges(b.lenses.size());
  // One lens per call on `jobs` threads; a lens whose map cannot be drawn is logged and left
  // without a thumbnail.
  auto run = [&](const std::function<void(size_t)>& body) {
    const ParallelOptions one_lens_each{
        .max_threads = size_t(std::max(1, jobs)), .min_items_per_thread = 1, .chunk = 1};
    ParallelFor(b.lenses.size(), [&](size_t i, size_t) {
      try {
        body(i);
      } catch (const std::exception& e) {
        LogWarning("lens ", b.lenses[i].lens_id, ": no thumbnail: ", e.what());
        maps[i].reset();
      }
    }, one_lens_each);
  };
  run([&](size_t i) {
    if (options.per_lens_scale && b.lenses[i].has_thumbnail) return;  // drawn before
    if (!b.lenses[i].outputs_current) return;
    if (b.lenses[i].record.verdict == Verdict::kError) return;
    maps[i] = ReadMap(b.lenses[i].output_dir / "deviations.csv");
    // At least +-PV/2 of the batch tolerance: a good lens looks pale, a defect stands out.
    const double pv = options.defaults.tolerances.pv_um;
    if (maps[i])
      ranges[i] =
          reports::CommonRange({&maps[i]->values}, 0.0, true, std::isfinite(pv) ? pv : 1.0);
  });
  ThumbnailScales scales;
  for (size_t i = 0; i < maps.size(); ++i)
    if (maps[i]) {
      scales.batch.min = scales.any ? std::min(scales.batch.min, ranges[i].min) : ranges[i].min;
      scales.batch.max = scales.any ? std::max(scales.batch.max, ranges[i].max) : ranges[i].max;
      scales.any = true;
    }
  // Thumbnails kept from an earlier call (per_lens_scale) count as maps too.
  for (const BatchLensResult& l : b.lenses) scales.any = scales.any || l.has_thumbnail;
  run([&](size_t i) {
    if (!maps[i]) return;
    BatchLensResult& l = b.lenses[i];
    const reports::ValueRange range = options.per_lens_scale ? ranges[i] : scales.batch;
    reports::MapPanel panel{"deviation", "\u00b5m", &maps[i]->mesh, maps[i]->values, range,
                            reports::Palette::kDiverging, 0.0, {}, {}};
    reports::WriteMapThumbnailPng(panel, options.thumbnail_px, l.output_dir / "thumb.png");
    l.has_thumbnail = true;
    l.thumbnail_min_um = range.min;
    l.thumbnail_max_um = range.max;
  });
  // A lens that ran without a thumbnail keeps none of an earlier run.
  for (const BatchLensResult& l : b.lenses)
    if (l.status != LensStatus::kNotRun && !l.has_thumbnail) try {
        RemoveAtomically(l.output_dir / "thumb.png");
      } catch (const IoError& e) {
        LogWarning("lens ", l.lens_id, ": ", e.what());
      }
  return scales;
}

// What decided a verdict, rebuilt from the lens's result.json (also for a lens skipped as
// already checked): the criteria with their fields and what VerdictGates reads. Nullopt when the
// file is missing or not of this form (an error result has no criteria).
std::optional<CheckResult> VerdictFromResultJson(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) return std::nullopt;
  try {
    const nlohmann::json j = ReadJsonFile(path);
    auto num = [](const nlohmann::json& v) {
      return v.is_number() ? v.get<double>() : kNaN;
    };
    CheckResult r;
    for (const nlohmann::json& c : j.at("criteria")) {
      Criterion k;
      k.name = c.at("name").get<std::string>();
      k.value = num(c.at("value"));
      k.limit = num(c.at("limit"));
      k.uncertainty = num(c.at("uncertainty"));
      k.count = c.at("count").get<size_t>();
      k.min_count = c.at("min_count").get<size_t>();
      // A criterion is never an error: anything but pass or fail reads as indeterminate.
      const Verdict v = VerdictFromString(c.at("verdict").get<std::string>());
      k.verdict = v == Verdict::kPass || v == Verdict::kFail ? v : Verdict::kIndeterminate;
      if (c.at("note").is_string()) k.note = c.at("note").get<std::string>();
      r.criteria.push_back(std::move(k));
    }
    const nlohmann::json& cov = j.at("coverage");
    r.coverage.sufficient = cov.at("sufficient").get<bool>();
    r.coverage.fraction = num(cov.at("covered_fraction"));
    r.coverage.aperture_mm = num(cov.at("aperture_mm"));
    r.coverage.aperture_source = cov.at("aperture_source").get<std::string>();
    r.coverage.min_fraction = num(cov.at("min_fraction"));
    r.plausibility.plausible = j.at("plausibility").at("plausible").get<bool>();
    r.plausibility.reason = j.at("plausibility").at("reason").get<std::string>();
    r.registration.converged = j.at("registration").at("converged").get<bool>();
    r.registration.termination = j.at("registration").at("termination").get<std::string>();
    return r;
  } catch (const std::exception& e) {  // an older or foreign result.json: the stored reason
    LogDebug(path.string(), ": no criteria read (", e.what(), ")");
    return std::nullopt;
  }
}

// The index's reason column: the verdict's gates and criteria in words; the stored reason (the
// error's message, or a result.json of another form) otherwise.
std::vector<std::string> ReasonForPeople(const BatchLensResult& l) {
  if (l.status == LensStatus::kNotRun) return {};
  if (l.outputs_current && l.record.verdict != Verdict::kError)
    if (const std::optional<CheckResult> r = VerdictFromResultJson(l.output_dir / "result.json"))
      return ReasonLines(VerdictGates(*r, r->plausibility), r->criteria);
  return {l.record.reason};
}

void WriteIndex(const BatchResult& b, const BatchOptions& options, const ThumbnailScales& scales,
                const std::string& title) {
  reports::IndexPage page;
  page.title = title.empty() ? "lensqc batch " + options.out_dir.filename().string() : title;
  page.summary_lines = {
      Str(b.lenses.size(), " lenses: ", b.pass, " pass, ", b.fail, " fail, ", b.indeterminate,
          " indeterminate, ", b.errors, " could not be checked",
          b.not_run ? Str(", ", b.not_run, " not run") : ""),
      Str("this run: ", b.checked, " checked, ", b.skipped, " skipped (already in the history), ",
          b.jobs, " workers, written ", UtcNowIso()),
      "click a column heading to sort; tick verdicts or type part of a lens id to filter"};
  page.summary_lines.insert(page.summary_lines.end(), b.pair_lines.begin(), b.pair_lines.end());
  const reports::IndexScale batch_scale{scales.batch.min, scales.batch.max, "\u00b5m",
                                        reports::Palette::kDiverging};
  if (!scales.any) {
    page.scale_caption = "no deviation maps";
  } else if (options.per_lens_scale) {
    page.scale_caption =
        "thumbnails: deviation from the design, each on its own scale (under it; symmetric, at "
        "least \u00b1PV tolerance / 2): blue below the design, red above";
  } else {
    page.scale = batch_scale;
    page.scale_caption = Str("thumbnails: deviation from the design, one colour scale for the "
                             "batch, ", ThreeDigits(scales.batch.min), " to ",
                             ThreeDigits(scales.batch.max), " \u00b5m: blue below the design, "
                             "red above");
  }
  // The figure columns: the figures table's kInIndex rows.
  for (const FigureSpec* f : FiguresOffered(kInIndex))
    page.figure_columns.push_back({f->Heading(), f->decimals});
  for (const BatchLensResult& l : b.lenses) {
    const HistoryRecord& r = l.record;
    reports::IndexRow row;
    row.lens_id = l.lens_id;
    if (l.status != LensStatus::kNotRun) row.verdict = r.verdict;
    row.status = StatusText(l);
    row.reason_lines = ReasonForPeople(l);
    if (const std::optional<Disposition>& d = l.disposition)  // beside the verdict, never for it
      row.reason_lines.push_back(Str("disposition: ", ToString(d->decision), " by ",
                                     d->operator_name, " (", d->reason, ")"));
    if (l.status != LensStatus::kNotRun) row.checked_utc = r.started_utc;
    for (const FigureSpec* f : FiguresOffered(kInIndex))
      row.figures.push_back(r.figures.Get(f->name));
    const fs::path rel = fs::relative(l.output_dir, options.out_dir);
    std::error_code ec;
    // Links only to the outputs of the row shown (a lens not run or whose outputs could not be
    // written may still hold an earlier run's files).
    if (l.has_thumbnail) {
      row.thumbnail_href = (rel / "thumb.png").generic_string();
      if (options.per_lens_scale)
        row.thumbnail_scale = reports::IndexScale{l.thumbnail_min_um, l.thumbnail_max_um,
                                                  "\u00b5m", reports::Palette::kDiverging};
    }
    if (l.outputs_current && fs::exists(l.output_dir / "report.png", ec))
      row.report_href = (rel / "report.png").generic_string();
    if (l.outputs_current && fs::exists(l.output_dir / "result.json", ec))
      row.result_href = (rel / "result.json").generic_string();
    page.rows.push_back(std::move(row));
  }
  reports::WriteIndexHtml(page, options.out_dir / "index.html");
}

}  // namespace

namespace {

// Every lens id is a safe folder name, unique ignoring case, and every lens's options are valid,
// before any lens runs.
void ValidateLenses(const std::vector<ManifestEntry>& lenses, const BatchOptions& options) {
  std::set<std::string> ids;
  for (const ManifestEntry& e : lenses) {
    ValidateLensId(e.lens_id);
    if (!ids.insert(AsciiLower(e.lens_id)).second)
      throw InvalidInputError(Str("duplicate lens id '", e.lens_id, "'"));
    OptionsForEntry(e, options.defaults).Validate();
  }
}

// The latest disposition of each lens's row, for the index (issue 32).
void AttachDispositions(const History& history, BatchResult& b) {
  std::map<long long, Disposition> latest;
  for (Disposition& d : history.Dispositions()) latest[d.check_id] = std::move(d);
  for (BatchLensResult& l : b.lenses)
    if (const auto it = latest.find(l.record.row_id); l.record.row_id && it != latest.end())
      l.disposition = it->second;
}

// The counts of the summary line from the lenses' statuses and verdicts.
void CountOutcomes(BatchResult& b) {
  for (const BatchLensResult& l : b.lenses) {
    switch (l.status) {
      case LensStatus::kChecked: ++b.checked; break;
      case LensStatus::kSkipped: ++b.skipped; break;
      case LensStatus::kNotRun: ++b.not_run; continue;
    }
    switch (l.record.verdict) {
      case Verdict::kPass: ++b.pass; break;
      case Verdict::kFail: ++b.fail; break;
      case Verdict::kIndeterminate: ++b.indeterminate; break;
      case Verdict::kError: ++b.errors; break;
    }
  }
  b.stopped = b.not_run > 0;
}

}  // namespace

BatchResult RunBatch(const std::vector<ManifestEntry>& lenses, const BatchOptions& options,
                     const ProgressCallback& progress) {
  options.Validate();
  const Timer total;
  BatchResult b;
  // More workers than cores only cost memory (one renderer and check each) and time.
  const int cores = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  b.jobs = options.jobs > 0 ? options.jobs : cores;
  if (b.jobs > cores) b.jobs_capped_from = b.jobs, b.jobs = cores;
  b.jobs = std::max(1, std::min<int>(b.jobs, static_cast<int>(std::max<size_t>(lenses.size(), 1))));
  b.reuse_older_results = options.reuse_older_results;
  ValidateLenses(lenses, options);
  // A path (SQLite) or a postgresql:// URL; only its masked form is shown or written.
  const fs::path db_location =
      options.db_path.empty() ? options.out_dir / "history.sqlite" : options.db_path;
  b.db_path = MaskedLocation(db_location.string());
  RefuseOutputsOverInputs(lenses, options, db_location);
  EnsureDirectory(options.out_dir);
  RemoveStaleTemporaries(options.out_dir);  // of the summaries and the index
  const fs::path lens_root = options.out_dir / "lenses";
  EnsureDirectory(lens_root);
  HistoryOptions history_options;
  history_options.stop = options.stop;  // a server that does not answer never outlasts a stop
  History history(db_location, history_options);

  b.lenses.resize(lenses.size());
  for (size_t i = 0; i < lenses.size(); ++i) {
    b.lenses[i].lens_id = lenses[i].lens_id;
    b.lenses[i].record.key.lens_id = lenses[i].lens_id;
    b.lenses[i].output_dir = LensOutputFolder(options.out_dir, lenses[i].lens_id);
  }

  DesignCache designs;
  std::mutex progress_mutex;
  BatchProgress state;
  state.total = lenses.size();
  std::atomic<size_t> next{0};
  std::atomic<bool> abort{false};
  std::exception_ptr fatal;
  const Timer check_timer;
  const bool want_renderer = WantsEglRenderer(options.defaults);

  const LensCheckRules rules{options.force, options.reuse_older_results, options.lensqc_version};
  auto process = [&](size_t i, render::DepthRenderer* renderer) {
    const CheckOptions o = OptionsForEntry(lenses[i], options.defaults);
    CheckLensIntoHistory(o, rules, history, designs, renderer, b.lenses[i]);
  };

  auto worker = [&] {
    const std::unique_ptr<render::RenderSession> gfx = StationRenderSession(want_renderer);
    while (!abort && !(options.stop && options.stop->load())) {
      const size_t i = next++;
      if (i >= lenses.size()) break;
      try {
        process(i, RendererOf(gfx));
      } catch (...) {
        // The history or the output folder failed: nothing more can be recorded.
        std::lock_guard<std::mutex> lock(progress_mutex);
        if (!fatal) fatal = std::current_exception();
        abort = true;
        break;
      }
      std::lock_guard<std::mutex> lock(progress_mutex);
      const BatchLensResult& l = b.lenses[i];
      ++state.done;
      if (l.status == LensStatus::kSkipped) ++state.skipped;
      else ++state.checked;
      if (l.record.verdict == Verdict::kFail) ++state.failed;
      if (l.record.verdict == Verdict::kIndeterminate) ++state.indeterminate;
      if (l.record.verdict == Verdict::kError) ++state.errors;
      state.elapsed_seconds = check_timer.Seconds();
      state.lenses_per_minute =
          state.elapsed_seconds > 0 ? 60.0 * state.checked / state.elapsed_seconds : 0.0;
      state.eta_seconds = state.checked > 0 ? (state.total - state.done) * state.elapsed_seconds /
                                                  state.checked
                                            : kNaN;
      state.last = &l;
      if (progress) {
        try {
          progress(state);
        } catch (...) {
          if (!fatal) fatal = std::current_exception();
          abort = true;
          break;
        }
      }
    }
  };
  std::vector<std::thread> threads;
  for (int t = 0; t < b.jobs; ++t) threads.emplace_back(worker);
  for (std::thread& t : threads) t.join();
  b.check_seconds = check_timer.Seconds();
  if (fatal) std::rethrow_exception(fatal);

  b.designs_prepared = designs.Prepared();
  AttachDispositions(history, b);
  WriteBatchOutputs(b, options);
  b.seconds = total.Seconds();
  return b;
}

namespace {

// The batch's pairs (issue 30): the lenses with current outputs whose jobs name one R and one L
// lens, judged, each pair's pair.json written, a line each for the index.
void WritePairs(BatchResult& b, const BatchOptions& options) {
  std::vector<fs::path> dirs;
  for (const BatchLensResult& l : b.lenses)
    if (l.outputs_current && l.status != LensStatus::kNotRun) dirs.push_back(l.output_dir);
  std::vector<std::string> notes;
  b.pair_lines.clear();
  b.pairs = FindPairs(dirs, notes);
  for (const PairResult& p : b.pairs) {
    const fs::path dir = options.out_dir / PairFolder(p);
    EnsureDirectory(dir);
    WritePairJson(p, dir / "pair.json");
    b.pair_lines.push_back(PairLine(p));
    LogInfo(b.pair_lines.back());
  }
  for (const std::string& n : notes) LogWarning(n);
  b.pair_lines.insert(b.pair_lines.end(), notes.begin(), notes.end());
}

}  // namespace

void WriteBatchOutputs(BatchResult& b, const BatchOptions& options, const std::string& title) {
  b.pass = b.fail = b.indeterminate = b.errors = 0;
  b.checked = b.skipped = b.not_run = 0;
  CountOutcomes(b);
  const ThumbnailScales scales = WriteThumbnails(b, options, b.jobs);
  WritePairs(b, options);  // before the summaries, which list the pairs
  WriteSummaries(b, options);
  WriteIndex(b, options, scales, title);
  b.index_html = options.out_dir / "index.html";
}

}  // namespace lensqc::qc
