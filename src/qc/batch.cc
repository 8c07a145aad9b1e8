#include "qc/batch.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <exception>
#include <fstream>
#include <future>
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
#include "core/parallel.h"
#include "core/timer.h"
#include "metrology/triangulate.h"
#include "reports/index_html.h"
#include "reports/page.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"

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

double ParseNumber(const std::string& text, const std::string& column, const std::string& path,
                   long line, bool allow_off) {
  if (allow_off && text == "off") return kNaN;
  size_t used = 0;
  double v = kNaN;
  try {
    v = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || !std::isfinite(v))
    throw InvalidInputError(AtLine(path, line, Str("column ", column, ": '", text, "' is not a ",
                                                   allow_off ? "number or 'off'" : "number")));
  return v;
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// JSON has no NaN or infinity: write null.
nlohmann::json Num(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string CsvNumber(double v) {
  if (!std::isfinite(v)) return "";
  std::ostringstream out;
  out << std::setprecision(10) << v;
  return out.str();
}

// The resolved options of a lens as stored and hashed: without the paths (their content is
// identified by hash) and the lens id (a key column of its own).
std::string OptionsForHistory(const CheckOptions& o) {
  nlohmann::json j = nlohmann::json::parse(CheckOptionsJson(o));
  j.erase("design");
  j.erase("measured");
  return j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::string HashOrEmpty(const fs::path& path) {
  try {
    return Sha256File(path);
  } catch (const IoError&) {
    return "";  // the check reports why the file cannot be read
  }
}

// Files a killed run may have left half-written in a lens folder (temporary names of the atomic
// writers); they are removed before the lens is checked again.
void RemoveStaleTemporaries(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    if (name.find(".tmp-") != std::string::npos) {
      std::error_code ignored;
      fs::remove(e.path(), ignored);
    }
  }
}

// Designs read and tessellated once per (path, face, SHA-256): the first lens that needs one
// prepares it while later ones wait for the same result.
class DesignCache {
 public:
  // Null if the design cannot be prepared (the check then reports why).
  std::shared_ptr<const PreparedDesign> Get(const CheckOptions& options, const std::string& sha) {
    if (sha.empty()) return nullptr;
    const std::string key = Str(fs::absolute(options.design_path).lexically_normal().string(), "|",
                                options.face ? *options.face : -1, "|", sha);
    std::promise<std::shared_ptr<const PreparedDesign>> promise;
    std::shared_future<std::shared_ptr<const PreparedDesign>> future;
    bool mine = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = cache_.find(key);
      if (it == cache_.end()) {
        future = promise.get_future().share();
        cache_.emplace(key, future);
        mine = true;
      } else {
        future = it->second;
      }
    }
    if (mine) {
      std::shared_ptr<const PreparedDesign> prepared;
      try {
        PreparedDesign p = PrepareDesign(options);
        if (p.sha256 == sha) prepared = std::make_shared<const PreparedDesign>(std::move(p));
        ++prepared_;
      } catch (const std::exception& e) {
        LogDebug("design ", options.design_path.string(), " not prepared: ", e.what());
      }
      promise.set_value(prepared);
    }
    return future.get();
  }
  size_t Prepared() const { return prepared_; }

 private:
  std::mutex mutex_;
  std::map<std::string, std::shared_future<std::shared_ptr<const PreparedDesign>>> cache_;
  std::atomic<size_t> prepared_{0};
};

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

// One worker's graphics: its own EGL context and renderer, made, used and destroyed on the
// worker's thread. Without EGL the checks make their own attempt (and record the warning).
struct WorkerRenderer {
  std::unique_ptr<render::EglContext> context;
  std::unique_ptr<render::DepthRenderer> renderer;
  explicit WorkerRenderer(bool wanted) {
    if (!wanted) return;
    try {
      context = std::make_unique<render::EglContext>();
      renderer = std::make_unique<render::DepthRenderer>(*context);
    } catch (const RenderError& e) {
      LogWarning("batch worker has no depth renderer: ", e.what());
      renderer.reset();
      context.reset();
    }
  }
  ~WorkerRenderer() {
    renderer.reset();  // GL objects go before their context
    context.reset();
  }
};

}  // namespace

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

std::vector<ManifestEntry> ReadManifest(const fs::path& csv_path) {
  std::error_code ec;
  if (fs::is_directory(csv_path, ec))
    throw IoError(csv_path.string() + ": is a folder, not a manifest (use --folder for a layout)");
  std::ifstream in(csv_path);
  if (!in) throw IoError(csv_path.string() + ": cannot open manifest");
  const std::string path = csv_path.string();
  const fs::path base = csv_path.has_parent_path() ? csv_path.parent_path() : fs::path(".");
  std::vector<std::string> header;
  std::map<std::string, int> column;
  std::vector<ManifestEntry> entries;
  std::map<std::string, long> seen;  // lower-case id -> line
  std::string line;
  long n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (n == 1 && line.rfind("\xEF\xBB\xBF", 0) == 0) line.erase(0, 3);  // UTF-8 BOM
    if (line.find_first_not_of(" \t") == std::string::npos || line[line.find_first_not_of(" \t")] == '#')
      continue;
    const std::vector<std::string> fields = SplitCsvLine(line, path, n);
    if (header.empty()) {
      header = fields;
      for (size_t i = 0; i < header.size(); ++i) {
        const std::string& name = header[i];
        if (std::find(std::begin(kManifestColumns), std::end(kManifestColumns), name) ==
            std::end(kManifestColumns)) {
          std::string known;
          for (const char* k : kManifestColumns) known += (known.empty() ? "" : ", ") + std::string(k);
          throw InvalidInputError(
              AtLine(path, n, Str("unknown column '", name, "' (known: ", known, ")")));
        }
        if (!column.emplace(name, static_cast<int>(i)).second)
          throw InvalidInputError(AtLine(path, n, Str("column '", name, "' appears twice")));
      }
      for (const char* required : {"lens_id", "design", "measured"})
        if (!column.count(required))
          throw InvalidInputError(AtLine(path, n, Str("missing required column '", required, "'")));
      continue;
    }
    if (fields.size() != header.size())
      throw InvalidInputError(AtLine(path, n, Str(fields.size(), " fields, but the header has ",
                                                  header.size())));
    auto get = [&](const char* name) -> std::string {
      const auto it = column.find(name);
      return it == column.end() ? std::string() : fields[it->second];
    };
    ManifestEntry e;
    e.line = n;
    e.lens_id = get("lens_id");
    try {
      ValidateLensId(e.lens_id);
    } catch (const InvalidInputError& err) {
      throw InvalidInputError(AtLine(path, n, err.what()));
    }
    const auto [it, fresh] = seen.emplace(Lower(e.lens_id), n);
    if (!fresh)
      throw InvalidInputError(AtLine(path, n, Str("duplicate lens id '", e.lens_id,
                                                  "' (first at line ", it->second, ")")));
    for (const char* required : {"design", "measured"})
      if (get(required).empty())
        throw InvalidInputError(AtLine(path, n, Str("empty '", required, "' for lens '", e.lens_id, "'")));
    e.design = fs::path(get("design")).is_absolute() ? fs::path(get("design")) : base / get("design");
    e.measured =
        fs::path(get("measured")).is_absolute() ? fs::path(get("measured")) : base / get("measured");
    auto number = [&](const char* name, bool allow_off) -> std::optional<double> {
      const std::string v = get(name);
      if (v.empty()) return std::nullopt;
      return ParseNumber(v, name, path, n, allow_off);
    };
    if (const auto f = number("face", false)) {
      if (*f < 0 || *f != std::floor(*f) || *f > 1e6)
        throw InvalidInputError(AtLine(path, n, Str("column face: '", get("face"),
                                                    "' is not a face index (0, 1, ...)")));
      e.face = static_cast<int>(*f);
    }
    e.probe_radius_mm = number("probe_radius_mm", false);
    e.refractive_index = number("index", false);
    e.aperture_mm = number("aperture_mm", false);
    e.pv_um = number("pv_um", true);
    e.rms_um = number("rms_um", true);
    e.mean_sphere_dpt = number("mean_sphere_dpt", true);
    e.cylinder_dpt = number("cylinder_dpt", true);
    entries.push_back(std::move(e));
  }
  if (in.bad()) throw IoError(path + ": read error");
  if (header.empty()) throw InvalidInputError(path + ": empty manifest (no header line)");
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
    if (!seen.emplace(Lower(e.lens_id), e.lens_id).second)
      throw InvalidInputError(Str(f.string(), ": lens id differs from '", seen[Lower(e.lens_id)],
                                  "' only in case"));
    auto pick = [&](const std::vector<std::string>& names) {
      std::vector<fs::path> found;
      for (const std::string& name : names)
        if (fs::exists(f / name, ec)) found.push_back(f / name);
      if (found.size() > 1)
        throw InvalidInputError(Str(f.string(), ": several candidate files (",
                                    found[0].filename().string(), ", ",
                                    found[1].filename().string(), "): keep one"));
      return found.empty() ? f / names.front() : found.front();
    };
    e.design = pick({"design.step", "design.stp", "design.iges", "design.igs"});
    e.measured = pick({"measured.xyz", "measured.csv", "measured.ply"});
    entries.push_back(std::move(e));
  }
  if (entries.empty()) throw InvalidInputError(dir.string() + ": no lens folders in it");
  return entries;
}

CheckOptions OptionsForEntry(const ManifestEntry& e, const CheckOptions& defaults) {
  CheckOptions o = defaults;
  o.lens_id = e.lens_id;
  o.design_path = e.design;
  o.measured_path = e.measured;
  if (e.face) o.face = e.face;
  if (e.probe_radius_mm) o.probe_radius_mm = *e.probe_radius_mm;
  if (e.refractive_index) o.refractive_index = *e.refractive_index;
  if (e.aperture_mm) o.aperture_mm = *e.aperture_mm;
  if (e.pv_um) o.tolerances.pv_um = *e.pv_um;
  if (e.rms_um) o.tolerances.rms_um = *e.rms_um;
  if (e.mean_sphere_dpt) o.tolerances.mean_sphere_dpt = *e.mean_sphere_dpt;
  if (e.cylinder_dpt) o.tolerances.cylinder_dpt = *e.cylinder_dpt;
  return o;
}

void BatchOptions::Validate() const {
  if (out_dir.empty()) throw InvalidInputError("BatchOptions.out_dir: no output folder given");
  if (jobs < 0) throw InvalidInputError(Str("BatchOptions.jobs must be >= 0, got ", jobs));
  if (thumbnail_px < 16 || thumbnail_px > 1024)
    throw InvalidInputError(Str("BatchOptions.thumbnail_px must be 16 to 1024, got ", thumbnail_px));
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

void WriteSummaries(BatchResult& b, const BatchOptions& options) {
  std::ostringstream csv;
  csv << "lens_id,status,verdict,rms_um,pv_um,mean_sphere_p95_dpt,cylinder_p95_dpt,outliers,"
         "points_used,points_read,check_seconds,reason,design,measured,design_sha256,"
         "measured_sha256,folder\n";
  nlohmann::json lenses = nlohmann::json::array();
  for (const BatchLensResult& l : b.lenses) {
    const HistoryRecord& r = l.record;
    const bool ran = l.status != LensStatus::kNotRun;
    const std::string verdict = ran ? ToString(r.verdict) : "not run";
    const std::string folder = fs::relative(l.output_dir, options.out_dir).string();
    csv << CsvField(l.lens_id) << "," << CsvField(ToString(l.status)) << "," << verdict << ","
        << CsvNumber(r.rms_um) << "," << CsvNumber(r.pv_um) << ","
        << CsvNumber(r.mean_sphere_p95_dpt) << "," << CsvNumber(r.cylinder_p95_dpt) << ","
        << (ran ? Str(r.outliers) : "") << "," << (ran ? Str(r.points_used) : "") << ","
        << (ran ? Str(r.points_read) : "") << "," << (ran ? CsvNumber(r.check_seconds) : "")
        << "," << CsvField(r.reason) << "," << CsvField(r.design_path) << ","
        << CsvField(r.measured_path) << "," << r.key.design_sha256 << ","
        << r.key.measured_sha256 << "," << CsvField(folder) << "\n";
    lenses.push_back({{"lens_id", l.lens_id},
                      {"status", ToString(l.status)},
                      {"verdict", verdict},
                      {"reason", r.reason},
                      {"rms_um", Num(r.rms_um)},
                      {"pv_um", Num(r.pv_um)},
                      {"mean_sphere_p95_dpt", Num(r.mean_sphere_p95_dpt)},
                      {"cylinder_p95_dpt", Num(r.cylinder_p95_dpt)},
                      {"outliers", r.outliers},
                      {"points_used", r.points_used},
                      {"points_read", r.points_read},
                      {"check_seconds", r.check_seconds},
                      {"started_utc", r.started_utc},
                      {"finished_utc", r.finished_utc},
                      {"design", {{"path", r.design_path}, {"sha256", r.key.design_sha256}}},
                      {"measured", {{"path", r.measured_path}, {"sha256", r.key.measured_sha256}}},
                      {"folder", folder}});
  }
  b.summary_csv = options.out_dir / "summary.csv";
  b.summary_json = options.out_dir / "summary.json";
  WriteFileAtomically(b.summary_csv, csv.str());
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
      {"jobs", b.jobs},
      {"designs_prepared", b.designs_prepared},
      {"check_seconds", b.check_seconds},
      {"lenses_per_minute", b.check_seconds > 0 ? Num(60.0 * b.checked / b.check_seconds) : nlohmann::json()},
      {"exit_code", b.ExitCode()},
      {"lenses", lenses}};
  // Replace, not throw: ids and paths are the user's bytes and need not be valid UTF-8.
  WriteFileAtomically(b.summary_json,
                      j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
}

// Thumbnails of every lens with a deviations.csv, in parallel, on one scale if asked. Returns
// the scale line for the index.
std::string WriteThumbnails(BatchResult& b, const BatchOptions& options, int jobs) {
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
    if (b.lenses[i].status == LensStatus::kNotRun) return;
    if (b.lenses[i].record.verdict == Verdict::kError) return;
    maps[i] = ReadMap(b.lenses[i].output_dir / "deviations.csv");
    // At least +-PV/2 of the batch tolerance: a good lens looks pale, a defect stands out.
    const double pv = options.defaults.tolerances.pv_um;
    if (maps[i]) ranges[i] = reports::CommonRange({&maps[i]->values}, 0.0, true, std::isfinite(pv) ? pv : 1.0);
  });
  reports::ValueRange common{0, 0};
  bool any = false;
  for (size_t i = 0; i < maps.size(); ++i)
    if (maps[i]) {
      common.min = any ? std::min(common.min, ranges[i].min) : ranges[i].min;
      common.max = any ? std::max(common.max, ranges[i].max) : ranges[i].max;
      any = true;
    }
  run([&](size_t i) {
    if (!maps[i]) return;
    reports::MapPanel panel{"deviation", "um", &maps[i]->mesh, maps[i]->values,
                            options.common_scale ? common : ranges[i],
                            reports::Palette::kDiverging, 0.0, {}};
    reports::WriteMapThumbnailPng(panel, options.thumbnail_px, b.lenses[i].output_dir / "thumb.png");
    b.lenses[i].has_thumbnail = true;
  });
  if (!any) return "no deviation maps";
  return options.common_scale
             ? Str("thumbnails: one colour scale for the batch, ", common.min, " to ", common.max,
                   " um (blue below the design, red above)")
             : "thumbnails: each on its own symmetric scale, at least +-PV tolerance / 2 (blue "
               "below the design, red above)";
}

void WriteIndex(const BatchResult& b, const BatchOptions& options, const std::string& scale_line) {
  reports::IndexPage page;
  page.title = "lensqc batch " + options.out_dir.filename().string();
  page.summary_lines = {
      Str(b.lenses.size(), " lenses: ", b.pass, " pass, ", b.fail, " fail, ", b.indeterminate,
          " indeterminate, ", b.errors, " could not be checked", b.not_run ? Str(", ", b.not_run, " not run") : ""),
      Str("this run: ", b.checked, " checked, ", b.skipped, " skipped (already in the history), ",
          b.jobs, " workers, written ", UtcNowIso()),
      scale_line,
      "click a column heading to sort"};
  for (const BatchLensResult& l : b.lenses) {
    const HistoryRecord& r = l.record;
    reports::IndexRow row;
    row.lens_id = l.lens_id;
    row.verdict = l.status == LensStatus::kNotRun ? "not run" : ToString(r.verdict);
    row.status = ToString(l.status);
    row.reason = r.reason;
    row.rms_um = r.rms_um;
    row.pv_um = r.pv_um;
    row.mean_sphere_p95_dpt = r.mean_sphere_p95_dpt;
    row.cylinder_p95_dpt = r.cylinder_p95_dpt;
    row.outliers = r.outliers;
    row.points_used = r.points_used;
    row.seconds = r.check_seconds;
    const fs::path rel = fs::relative(l.output_dir, options.out_dir);
    std::error_code ec;
    if (l.has_thumbnail) row.thumbnail_href = (rel / "thumb.png").generic_string();
    if (fs::exists(l.output_dir / "report.png", ec)) row.report_href = (rel / "report.png").generic_string();
    if (fs::exists(l.output_dir / "result.json", ec)) row.result_href = (rel / "result.json").generic_string();
    page.rows.push_back(std::move(row));
  }
  reports::WriteIndexHtml(page, options.out_dir / "index.html");
}

}  // namespace

BatchResult RunBatch(const std::vector<ManifestEntry>& lenses, const BatchOptions& options,
                     const ProgressCallback& progress) {
  options.Validate();
  const Timer total;
  BatchResult b;
  b.jobs = options.jobs > 0 ? options.jobs
                            : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  b.jobs = std::max(1, std::min<int>(b.jobs, static_cast<int>(std::max<size_t>(lenses.size(), 1))));
  {
    std::set<std::string> ids;
    for (const ManifestEntry& e : lenses) {
      ValidateLensId(e.lens_id);
      if (!ids.insert(Lower(e.lens_id)).second)
        throw InvalidInputError(Str("duplicate lens id '", e.lens_id, "'"));
      OptionsForEntry(e, options.defaults).Validate();
    }
  }
  EnsureDirectory(options.out_dir);
  const fs::path lens_root = options.out_dir / "lenses";
  EnsureDirectory(lens_root);
  b.db_path = options.db_path.empty() ? options.out_dir / "history.sqlite" : options.db_path;
  History history(b.db_path);

  b.lenses.resize(lenses.size());
  for (size_t i = 0; i < lenses.size(); ++i) {
    b.lenses[i].lens_id = lenses[i].lens_id;
    b.lenses[i].record.key.lens_id = lenses[i].lens_id;
    b.lenses[i].output_dir = fs::absolute(lens_root / lenses[i].lens_id);
  }

  DesignCache designs;
  std::mutex progress_mutex;
  BatchProgress state;
  state.total = lenses.size();
  std::atomic<size_t> next{0};
  std::atomic<bool> abort{false};
  std::exception_ptr fatal;
  const Timer check_timer;
  const bool want_renderer = options.defaults.depth_buffer_stage;

  auto process = [&](size_t i, render::DepthRenderer* renderer) {
    const ManifestEntry& e = lenses[i];
    BatchLensResult& out = b.lenses[i];
    const CheckOptions o = OptionsForEntry(e, options.defaults);
    const std::string options_json = OptionsForHistory(o);
    const HistoryKey key{e.lens_id, HashOrEmpty(o.design_path), HashOrEmpty(o.measured_path),
                         Sha256Hex(options_json)};
    std::error_code ec;
    if (!options.force) {
      if (std::optional<HistoryRecord> found = history.Find(key);
          found && fs::exists(out.output_dir / "result.json", ec)) {
        out.record = std::move(*found);
        out.status = LensStatus::kSkipped;
        return;
      }
    }
    const std::string started = UtcNowIso();
    const std::shared_ptr<const PreparedDesign> prepared = designs.Get(o, key.design_sha256);
    RemoveStaleTemporaries(out.output_dir);
    CheckResult r = RunCheck(o, prepared.get(), renderer);
    try {
      WriteCheckOutputs(r, out.output_dir);
    } catch (const IoError& err) {
      // The lens is recorded as not checkable; its folder may be unusable, the batch goes on.
      r.verdict = Verdict::kError;
      r.reason = Str("outputs could not be written: ", err.what());
    }
    out.record = MakeHistoryRecord(r, key, options_json, started, UtcNowIso(), out.output_dir);
    history.Record(out.record);  // only now: the lens's files are complete
    out.status = LensStatus::kChecked;
  };

  auto worker = [&] {
    WorkerRenderer gfx(want_renderer);
    while (!abort && !(options.stop && options.stop->load())) {
      const size_t i = next++;
      if (i >= lenses.size()) break;
      try {
        process(i, gfx.renderer.get());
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
      if (l.record.verdict == Verdict::kFail || l.record.verdict == Verdict::kIndeterminate) ++state.failed;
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
  const std::string scale_line = WriteThumbnails(b, options, b.jobs);
  WriteSummaries(b, options);
  WriteIndex(b, options, scale_line);
  b.index_html = options.out_dir / "index.html";
  b.seconds = total.Seconds();
  return b;
}

}  // namespace lensqc::qc
