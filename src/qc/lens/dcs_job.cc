#include "qc/lens/dcs_job.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>
#include <set>
#include <string_view>
#include <utility>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"
#include "core/text.h"
#include "core/text_lines.h"

namespace lensqc::qc {
namespace {

constexpr InputKind kDcsKind{"DCS job file", kDcsMaxBytes};

std::string Upper(std::string_view s) {
  std::string out(s);
  for (char& c : out)
    if (c >= 'a' && c <= 'z') c = static_cast<char>(c - 'a' + 'A');
  return out;
}

bool IsTrimmed(char c) { return c == ' ' || c == '\t' || (c >= 0x1C && c <= 0x1E); }

std::string_view Trim(std::string_view s) {
  while (!s.empty() && IsTrimmed(s.front())) s.remove_prefix(1);
  while (!s.empty() && IsTrimmed(s.back())) s.remove_suffix(1);
  return s;
}

std::vector<std::string_view> SplitFields(std::string_view value) {
  std::vector<std::string_view> fields;
  size_t start = 0;
  while (true) {
    const size_t semi = value.find(';', start);
    fields.push_back(Trim(value.substr(start, semi == std::string_view::npos ? semi : semi - start)));
    if (semi == std::string_view::npos) return fields;
    start = semi + 1;
  }
}

// A decimal number of the whole field ("+1.25", "-0.50", "1.600"); nullopt otherwise.
std::optional<double> ParseNumber(std::string_view s) {
  if (!s.empty() && s.front() == '+') {
    s.remove_prefix(1);  // from_chars takes no '+'
    if (!s.empty() && s.front() == '-') return std::nullopt;
  }
  double v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || end != s.data() + s.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

// "FILE:LINE: LABEL: message".
[[noreturn]] void Fail(const std::string& path, const DcsRecord& r, const std::string& message) {
  throw InvalidInputError(AtLine(path, r.line, Str(r.label, ": ", message)));
}

double NumberOf(const std::string& path, const DcsRecord& r, std::string_view field) {
  const auto v = ParseNumber(field);
  if (!v) Fail(path, r, Str("'", Excerpt(field), "' is not a number"));
  return *v;
}

std::string Range(double lo, double hi, const char* unit) {
  return Str(lo, "..", hi, *unit ? " " : "", unit);
}

// ---- Records --------------------------------------------------------------------------------

std::string ReadBounded(std::istream& in, const std::string& name) {
  std::string data;
  std::vector<char> buf(1 << 16);
  while (true) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const auto n = static_cast<size_t>(in.gcount());
    if (n == 0) break;
    data.append(buf.data(), n);
    if (data.size() > kDcsMaxBytes)
      throw InvalidInputError(Str(name, ": more than the ", ByteCountText(kDcsMaxBytes),
                                  " a DCS job file may be; read no further"));
  }
  if (in.bad()) throw IoError(Str(name, ": cannot be read"));
  return data;
}

std::vector<DcsRecord> SplitRecords(std::string_view data, const std::string& name) {
  std::vector<DcsRecord> records;
  TextLines lines(data);
  std::string_view line;
  while (lines.Next(&line)) {
    line = Trim(line);
    if (line.empty()) continue;
    const size_t eq = line.find('=');
    const std::string_view label = eq == std::string_view::npos ? line : Trim(line.substr(0, eq));
    if (eq == std::string_view::npos || label.empty() ||
        label.find_first_of(" \t") != std::string_view::npos)
      throw InvalidInputError(AtLine(name, lines.number(),
                                     Str("'", Excerpt(line), "' is not a LABEL=value record")));
    if (records.size() >= kDcsMaxRecords)
      throw InvalidInputError(AtLine(name, lines.number(),
                                     Str("more than ", kDcsMaxRecords,
                                         " records: not a job file lensqc reads")));
    records.push_back({std::string(label), std::string(Trim(line.substr(eq + 1))),
                       lines.number(), false});
  }
  return records;
}

// ---- The frame trace ------------------------------------------------------------------------

struct RawTrace {
  const DcsRecord* trcfmt = nullptr;
  char eye = 'R';  // 'R', 'L' or 'B'
  char kind = 'F';
  bool equiangular = true;
  size_t count = 0;
  std::vector<double> radius_mm;
  std::vector<double> angle_deg;
};

RawTrace StartTrace(const std::string& path, const DcsRecord& r) {
  const auto f = SplitFields(r.value);
  if (f.size() < 4 || f.size() > 5)
    Fail(path, r, Str("'", Excerpt(r.value), "' is not format;count;E|U;R|L|B[;F|P|D]"));
  RawTrace t;
  t.trcfmt = &r;
  const double format = NumberOf(path, r, f[0]);
  if (format != 1)
    Fail(path, r, Str("format '", Excerpt(f[0]), "' is not read (only format 1: ASCII radii "
                      "in 0.01 mm)"));
  const double count = NumberOf(path, r, f[1]);
  if (count != std::floor(count) || count < 3)
    Fail(path, r, Str("'", Excerpt(f[1]), "' is not a count of 3 or more radii"));
  if (count > static_cast<double>(kDcsMaxTracePoints))
    Fail(path, r, Str(Excerpt(f[1]), " radii, more than the ", kDcsMaxTracePoints,
                      " lensqc reads"));
  t.count = static_cast<size_t>(count);
  const std::string spacing = Upper(f[2]), eye = Upper(f[3]);
  const std::string kind = f.size() == 5 ? Upper(f[4]) : std::string("F");
  if (spacing != "E" && spacing != "U")
    Fail(path, r, Str("'", Excerpt(f[2]), "' is neither E (equal angles) nor U (angles given)"));
  if (eye != "R" && eye != "L" && eye != "B")
    Fail(path, r, Str("'", Excerpt(f[3]), "' is not an eye (R, L or B)"));
  if (kind != "F" && kind != "P" && kind != "D")
    Fail(path, r, Str("'", Excerpt(f[4]), "' is not F (frame), P (pattern) or D (demo lens)"));
  t.equiangular = spacing == "E";
  t.eye = eye[0];
  t.kind = kind[0];
  t.radius_mm.reserve(t.count);
  return t;
}

// An R record's radii (0.01 mm) or an A record's angles (0.01 degree) appended to `t`.
void AddTraceValues(const std::string& path, const DcsRecord& r, bool radii, RawTrace& t) {
  if (!radii && t.equiangular)
    Fail(path, r, Str("angles for a trace of equal angles (E) on line ", t.trcfmt->line));
  std::vector<double>& values = radii ? t.radius_mm : t.angle_deg;
  const auto f = SplitFields(r.value);
  for (size_t i = 0; i < f.size(); ++i) {
    if (f[i].empty() && i + 1 == f.size() && i > 0) break;  // a trailing ';'
    const double v = NumberOf(path, r, f[i]) / 100.0;
    if (values.size() >= t.count)
      Fail(path, r, Str("more ", radii ? "radii" : "angles", " than the ", t.count,
                        " TRCFMT declares on line ", t.trcfmt->line));
    if (radii && !(v >= 5 && v <= 60))
      Fail(path, r, Str("radius ", Fixed(v, 2), " mm ('", Excerpt(f[i]),
                        "') is outside 5..60 mm"));
    if (!radii && !(v >= 0 && v < 360 && (values.empty() || v > values.back())))
      Fail(path, r, Str("angle ", Fixed(v, 2), " degrees ('", Excerpt(f[i]),
                        "') is not in [0, 360) and above the one before"));
    values.push_back(v);
  }
}

void FinishTrace(const std::string& path, RawTrace& t) {
  if (t.radius_mm.size() != t.count)
    Fail(path, *t.trcfmt, Str(t.count, " radii declared, ", t.radius_mm.size(), " given"));
  if (t.equiangular) {
    t.angle_deg.resize(t.count);  // 360 i / N
    for (size_t i = 0; i < t.count; ++i)
      t.angle_deg[i] = 360.0 * static_cast<double>(i) / static_cast<double>(t.count);
    return;
  }
  if (t.angle_deg.size() != t.count)
    Fail(path, *t.trcfmt, Str(t.count, " angles declared (U), ", t.angle_deg.size(), " given"));
  // The outline must go round its centre: no two neighbouring radii 180 degrees apart or more.
  double gap = 360.0 - t.angle_deg.back() + t.angle_deg.front();
  for (size_t i = 1; i < t.count; ++i) gap = std::max(gap, t.angle_deg[i] - t.angle_deg[i - 1]);
  if (gap >= 180.0)
    Fail(path, *t.trcfmt, Str("the angles leave a gap of ", Fixed(gap, 2),
                              " degrees: the trace does not go round its centre"));
}

// The datasets: TRCFMT, then its R (and for U its A) records; REM records may come between, any
// other label ends the dataset. Marks the trace records used.
std::vector<RawTrace> CollectTraces(const std::string& path, std::vector<DcsRecord>& records) {
  std::vector<RawTrace> traces;
  bool open = false;
  for (DcsRecord& r : records) {
    const std::string label = Upper(r.label);
    if (label == "R" || label == "A") {
      if (!open) Fail(path, r, "trace values without a TRCFMT record before them");
      AddTraceValues(path, r, label == "R", traces.back());
      r.used = true;
      continue;
    }
    if (label == "REM") continue;
    if (open) FinishTrace(path, traces.back());
    open = label == "TRCFMT";
    if (open) {
      traces.push_back(StartTrace(path, r));
      r.used = true;
    }
  }
  if (open) FinishTrace(path, traces.back());
  return traces;
}

// The left eye's outline from the right's: mirrored about the vertical axis (angle 180 - a).
DcsTrace Mirrored(const DcsTrace& right) {
  std::vector<std::pair<double, double>> pts;
  pts.reserve(right.radius_mm.size());
  for (size_t i = 0; i < right.radius_mm.size(); ++i) {
    double a = 180.0 - right.angle_deg[i];
    if (a < 0) a += 360.0;
    pts.emplace_back(a, right.radius_mm[i]);
  }
  std::sort(pts.begin(), pts.end());
  DcsTrace left = right;
  left.eye = 'L';
  left.mirrored = true;
  for (size_t i = 0; i < pts.size(); ++i) left.angle_deg[i] = pts[i].first, left.radius_mm[i] = pts[i].second;
  return left;
}

// The trace of `eye` ('R' or 'L') among the datasets; a second one for an eye is an error.
std::optional<DcsTrace> TraceForEye(const std::string& path, const std::vector<RawTrace>& raw,
                                    char eye, std::vector<std::string>& notes) {
  std::optional<DcsTrace> found;
  const RawTrace* first = nullptr;
  for (const RawTrace& t : raw) {
    if (t.eye != eye && t.eye != 'B') continue;
    if (first)
      Fail(path, *t.trcfmt, Str("a second trace for the ", eye == 'R' ? "right" : "left",
                                " eye (the first on line ", first->trcfmt->line, ")"));
    first = &t;
    DcsTrace d;
    d.eye = t.eye == 'B' ? 'R' : t.eye;
    d.kind = t.kind;
    d.equiangular = t.equiangular;
    d.radius_mm = t.radius_mm;
    d.angle_deg = t.angle_deg;
    d.line = t.trcfmt->line;
    found = (t.eye == 'B' && eye == 'L') ? Mirrored(d) : d;
  }
  if (!found && !raw.empty())
    notes.push_back(Str("the job's frame trace is for the ", eye == 'R' ? "left" : "right",
                        " eye only: the ", eye == 'R' ? "right" : "left", " eye has no outline"));
  return found;
}

// ---- Labels ---------------------------------------------------------------------------------

struct NumberLabel {
  const char* label;
  std::optional<double> DcsEyeValues::*field;
  double lo, hi;
  const char* unit;
};

// lensqc's plausibility ranges (the issue's for SPH, CYL, AX, ADD, LIND; the rest generous bounds
// of real frames and prescriptions), not the standard's.
constexpr NumberLabel kNumberLabels[] = {
    {"SPH", &DcsEyeValues::sphere_dpt, -30, 30, "D"},
    {"CYL", &DcsEyeValues::cylinder_dpt, -15, 15, "D"},
    {"AX", &DcsEyeValues::axis_deg, 0, 180, "degrees"},
    {"ADD", &DcsEyeValues::addition_dpt, 0, 5, "D"},
    {"PRVM", &DcsEyeValues::prism_dpt, 0, 20, "prism dioptres"},
    {"PRVA", &DcsEyeValues::prism_base_deg, 0, 360, "degrees"},
    {"LIND", &DcsEyeValues::index, 1.4, 2.0, ""},
    {"IPD", &DcsEyeValues::distance_pd_mm, 10, 50, "mm"},
    {"NPD", &DcsEyeValues::near_pd_mm, 10, 50, "mm"},
    {"SEGHT", &DcsEyeValues::segment_height_mm, 0, 80, "mm"},
    {"OCHT", &DcsEyeValues::oc_height_mm, 0, 80, "mm"},
    {"HBOX", &DcsEyeValues::box_width_mm, 10, 100, "mm"},
    {"VBOX", &DcsEyeValues::box_height_mm, 5, 100, "mm"},
};

const NumberLabel* FindNumberLabel(const std::string& upper) {
  for (const NumberLabel& n : kNumberLabels)
    if (upper == n.label) return &n;
  return nullptr;
}

// The field of `eye` in a per-eye value: "R;L" or one value for both; "" or "?" is no value, an
// error for the eye asked in a pair. Both fields of a pair go through `check`.
template <typename Check>
std::optional<std::string_view> EyeField(const std::string& path, const DcsRecord& r, char eye,
                                         const Check& check) {
  const auto f = SplitFields(r.value);
  if (f.size() > 2) Fail(path, r, Str("'", Excerpt(r.value), "' is not a value or an R;L pair"));
  auto present = [](std::string_view s) { return !s.empty() && s != "?"; };
  for (std::string_view s : f)
    if (present(s)) check(s);
  if (f.size() == 1) return present(f[0]) ? std::optional<std::string_view>(f[0]) : std::nullopt;
  const std::string_view mine = eye == 'R' ? f[0] : f[1];
  if (!present(mine))
    Fail(path, r, Str("the R;L pair '", Excerpt(r.value), "' has no value for the ",
                      eye == 'R' ? "right" : "left", " eye"));
  return mine;
}

void ReadNumber(const std::string& path, const DcsRecord& r, const NumberLabel& n, char eye,
                DcsEyeValues& v) {
  auto check = [&](std::string_view s) {
    const double x = NumberOf(path, r, s);
    if (!(x >= n.lo && x <= n.hi))
      Fail(path, r, Str("'", Excerpt(s), "' is outside ", Range(n.lo, n.hi, n.unit)));
  };
  const auto field = EyeField(path, r, eye, check);
  if (field) v.*n.field = *ParseNumber(*field);
}

void ReadLensType(const std::string& path, const DcsRecord& r, char eye, DcsEyeValues& v,
                  std::vector<std::string>& notes) {
  const auto field = EyeField(path, r, eye, [](std::string_view) {});
  if (!field) return;
  v.lens_type_code = Upper(*field);
  if (*v.lens_type_code == "SV") v.lens_type = LensType::kSingleVision;
  else if (*v.lens_type_code == "PR") v.lens_type = LensType::kProgressive;
  else
    notes.push_back(Str("LTYPE '", Excerpt(*v.lens_type_code),
                        "' has no lensqc lens type (SV single vision and PR progressive have)"));
}

// The eye asked, or the one DO names.
char ChooseEye(const std::string& path, const DcsRecord* do_record, char asked) {
  if (asked >= 'a' && asked <= 'z') asked = static_cast<char>(asked - 'a' + 'A');
  if (asked != 0 && asked != 'R' && asked != 'L')
    throw InvalidInputError(Str(path, ": the eye asked must be R or L"));
  if (!do_record) {
    if (asked == 0)
      throw InvalidInputError(Str(path, ": no eye asked (R or L) and no DO record naming one"));
    return asked;
  }
  const std::string d = Upper(do_record->value);
  if (d != "R" && d != "L" && d != "B" && d != "N")
    Fail(path, *do_record, Str("'", Excerpt(do_record->value), "' is not R, L, B or N"));
  if (d == "N") Fail(path, *do_record, "'N': the job processes no lens");
  if (asked == 0) {
    if (d == "B") Fail(path, *do_record, "'B' names both eyes: ask for one (R or L)");
    return d[0];
  }
  if (d != "B" && d[0] != asked)
    Fail(path, *do_record, Str("the job processes the ", d == "R" ? "right" : "left",
                               " eye only; the ", asked == 'R' ? "right" : "left",
                               " eye was asked"));
  return asked;
}

std::string Unquoted(std::string_view s) {
  if (s.size() >= 2 && s.front() == '"' && s.back() == '"') s = s.substr(1, s.size() - 2);
  return std::string(s);
}

// Interprets the labels lensqc reads (other than the trace's) and counts the others.
void ReadLabels(DcsJob& job, char asked) {
  std::map<std::string, const DcsRecord*> seen;
  std::set<std::string> unused;
  for (DcsRecord& r : job.records) {
    const std::string label = Upper(r.label);
    const bool interpreted = label == "JOB" || label == "DO" || label == "DBL" ||
                             label == "LTYPE" || FindNumberLabel(label);
    if (!interpreted) {
      if (!r.used) unused.insert(label);
      continue;
    }
    const auto [it, fresh] = seen.emplace(label, &r);
    if (!fresh) Fail(job.path, r, Str("given twice (first on line ", it->second->line, ")"));
    r.used = true;
  }
  const auto find = [&](const char* l) {
    const auto it = seen.find(l);
    return it == seen.end() ? nullptr : it->second;
  };
  job.eye = ChooseEye(job.path, find("DO"), asked);
  if (const DcsRecord* d = find("DO")) job.eyes_to_process = Upper(d->value);
  if (const DcsRecord* j = find("JOB")) job.job = Unquoted(j->value);
  if (const DcsRecord* b = find("DBL")) {
    const double x = NumberOf(job.path, *b, b->value);
    if (!(x >= 0 && x <= 40)) Fail(job.path, *b, Str("'", Excerpt(b->value), "' is outside 0..40 mm"));
    job.bridge_mm = x;
  }
  for (const NumberLabel& n : kNumberLabels)
    if (const DcsRecord* r = find(n.label)) ReadNumber(job.path, *r, n, job.eye, job.values);
  if (const DcsRecord* t = find("LTYPE")) ReadLensType(job.path, *t, job.eye, job.values, job.notes);
  job.unused_labels = unused.size();
}

}  // namespace

DcsJob ParseDcsJob(std::istream& in, const std::string& name, char eye) {
  const std::string data = ReadBounded(in, name);
  DcsJob job;
  job.path = name;
  job.records = SplitRecords(data, name);
  const std::vector<RawTrace> traces = CollectTraces(name, job.records);
  ReadLabels(job, eye);
  job.values.trace = TraceForEye(name, traces, job.eye, job.notes);
  return job;
}

DcsJob ReadDcsJob(const std::filesystem::path& path, char eye) {
  std::ifstream in = OpenForReading(path, kDcsKind);
  return ParseDcsJob(in, path.string(), eye);
}

}  // namespace lensqc::qc
