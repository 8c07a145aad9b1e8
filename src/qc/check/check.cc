#include "qc/check/check.h"

#include <openssl/evp.h>

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <exception>
#include <fstream>
#include <future>
#include <mutex>
#include <nlohmann/json.hpp>
#include <numeric>
#include <string_view>
#include <thread>
#include <unordered_map>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"
#include "core/power.h"
#include "core/progress.h"
#include "core/timer.h"
#include "metrology/jet_curvature.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"
#include "metrology/probe.h"
#include "qc/check/check_stages.h"
#include "qc/check/memory_estimate.h"
#include "qc/lens/design_symmetry.h"
#include "qc/lens/json_io.h"
#include "qc/check/options.h"
#include "qc/check/tessellation_cache.h"
#include "registration/exact_refinement.h"
#include "render/render_session.h"
#include "render/view.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// A registration started from the fixture that ends above this residual RMS (um) is checked
// against one from the registration's own guess: a good lens fits to its noise (0.1-1 um).
constexpr double kFixtureStartTrustedRmsUm = 1.5;

}  // namespace

registration::LensRegistrationOptions DefaultCheckRegistration() {
  registration::LensRegistrationOptions o;
  o.depth_buffer.chords_mm = {0.05, 0.01, 0.002};
  o.depth_buffer.pixels = {128, 256, 512};
  o.depth_buffer.coarse_xtol_factor = 30;  // see DefaultCheckRegistration's comment
  return o;
}

void Tolerances::Validate() const {
  // The table checks whole options; the other fields keep their (valid) defaults.
  CheckOptions o;
  o.tolerances = *this;
  ValidateOptionTable(o);
}

void CheckOptions::Validate() const {
  if (design_path.empty()) throw InvalidInputError("check: no design file given");
  if (measured_path.empty()) throw InvalidInputError("check: no measurement file given");
  ValidateOptionTable(*this);
  registration.Validate();  // rules between fields (a bobyqa box larger than its first step)
}

ToleranceFile ReadToleranceFile(const std::filesystem::path& path, const Tolerances& defaults) {
  CheckOptions o;
  o.tolerances = defaults;
  ApplyToleranceFile(path, o);
  return ToleranceFile{o.tolerances, o.uncertainty_um, o.power_uncertainty_dpt};
}

namespace {
// Lower-case hex of a digest.
std::string HexDigest(const unsigned char* digest, unsigned int len) {
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < len; ++i) {
    out += hex[digest[i] >> 4];
    out += hex[digest[i] & 15];
  }
  return out;
}
}  // namespace

bool HasOtherSurface(const CheckOptions& o) {
  return !std::isnan(o.front_radius_mm) || !o.other_design_path.empty() || o.other_face;
}

struct Sha256Stream::Context {
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> ctx{EVP_MD_CTX_new(), EVP_MD_CTX_free};
};

Sha256Stream::Sha256Stream() : context_(std::make_unique<Context>()) {
  if (!context_->ctx || EVP_DigestInit_ex(context_->ctx.get(), EVP_sha256(), nullptr) != 1)
    throw IoError("SHA-256 is not available");
}
Sha256Stream::~Sha256Stream() = default;

void Sha256Stream::Update(std::string_view bytes) {
  EVP_DigestUpdate(context_->ctx.get(), bytes.data(), bytes.size());
}

std::string Sha256Stream::Hex() {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_DigestFinal_ex(context_->ctx.get(), digest, &len);
  return HexDigest(digest, len);
}

std::string Sha256File(const std::filesystem::path& path) {
  std::ifstream in = OpenForReading(path);
  Sha256Stream hash;
  std::vector<char> buffer(1 << 16);
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    if (in.gcount() > 0) hash.Update(std::string_view(buffer.data(), static_cast<size_t>(in.gcount())));
  }
  if (in.bad()) throw IoError(path.string() + ": read error");
  return hash.Hex();
}

int ExitCode(const CheckResult& r) {
  switch (r.verdict) {
    case Verdict::kPass: return 0;
    case Verdict::kFail:
    case Verdict::kIndeterminate: return 1;
    case Verdict::kError: return 2;
  }
  return 2;
}

std::string Sha256Hex(std::string_view bytes) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  if (EVP_Digest(bytes.data(), bytes.size(), digest, &len, EVP_sha256(), nullptr) != 1)
    throw IoError("SHA-256 is not available");
  return HexDigest(digest, len);
}

std::string GeometrySha256(const ExactSurface& surface) {
  constexpr int kGrid = 33;
  const UvBox box = surface.Domain();
  std::string bytes;
  bytes.reserve(kGrid * kGrid * 25);
  for (int j = 0; j < kGrid; ++j)
    for (int i = 0; i < kGrid; ++i) {
      const Vec2 uv(box.min.x() + (box.max.x() - box.min.x()) * i / (kGrid - 1),
                    box.min.y() + (box.max.y() - box.min.y()) * j / (kGrid - 1));
      if (!surface.Contains(uv)) {
        bytes += 'o';
        continue;
      }
      const Vec3 p = surface.Evaluate(uv).position;
      bytes += Str('i', std::llround(p.x() * 1e6), ',', std::llround(p.y() * 1e6), ',',
                   std::llround(p.z() * 1e6), ';');
    }
  return Sha256Hex(bytes);
}

namespace {

// The stage that follows a timed one, in words for the progress line (core/progress.h).
const char* StageAfter(std::string_view done) {
  static constexpr std::pair<std::string_view, const char*> kNext[] = {
      {"read_design", "reading the measurement"},
      {"read_measurement", "probe compensation"},
      {"probe_compensation", "registration"},
      {"registration", "deviation rounds"},
      {"deviation", "coverage"},
      {"coverage", "placement"},
      {"placement", "statistics"},
      {"statistics", "form (Zernike)"},
      {"form_language", "surface power"},
      {"surface_power", "reference points, uncertainty, verdict"},
  };
  for (const auto& [name, next] : kNext)
    if (name == done) return next;
  return "verdict";
}

// Times the stages of a check into CheckResult::stage_seconds (snake_case names), and names the
// next one (with the points read) to the progress line.
class StageClock {
 public:
  explicit StageClock(CheckResult& r) : r_(r) { ProgressStage("reading the design"); }
  void Lap(const char* name) {
    r_.stage_seconds.emplace_back(name, timer_.Seconds());
    ProgressStage(StageAfter(name), r_.points_read);
    timer_.Restart();
  }

 private:
  CheckResult& r_;
  Timer timer_;
};

bool DepthStageOn(const CheckOptions& o) {
  return o.registration.depth_buffer_stage;
}

// The design read and hashed, without the depth-buffer levels (RunCheck tessellates those on a
// second thread while the measurement is read).
PreparedDesign ReadDesignOnly(const CheckOptions& options) {
  PreparedDesign p;
  nurbs::DesignReadOptions dro;
  dro.face = options.face;
  // The translated shape is cached beside the tessellations, keyed by the file's hash, taken
  // before and after the read: a file that changed meanwhile is refused and its key forgotten.
  dro.cache_dir = options.tessellation_cache_dir;
  try {
    dro.sha256 = Sha256File(options.design_path);
  } catch (const IoError&) {
    // ReadDesign says why the file cannot be read.
  }
  p.design = std::make_shared<const nurbs::Design>(nurbs::ReadDesign(options.design_path, dro));
  p.sha256 = Sha256File(options.design_path);
  if (p.sha256 != dro.sha256) {
    nurbs::ForgetCachedDesign(dro);
    throw InvalidInputError(options.design_path.string() +
                            ": the design file changed while it was read; check again");
  }
  p.geometry_sha256 = GeometrySha256(*p.design->surface);
  return p;
}

registration::ExactRefinementOptions FitOptionsFor(const CheckOptions& o, const CheckInputs& in);

// The levels of `chords`, none made yet (empty meshes).
registration::DesignLevels UnmadeLevels(const std::vector<double>& chords) {
  registration::DesignLevels levels;
  levels.chords_mm = chords;
  levels.meshes.resize(chords.size());
  levels.achieved_chords_mm.assign(chords.size(), 0.0);
  levels.seconds.assign(chords.size(), 0.0);
  levels.images.resize(chords.size());
  return levels;
}

// Level k's depth image drawn now, where the CPU rasteriser would draw it in the registration: it
// depends on the design alone (registration::DepthLevelView), so it is drawn beside the guess, and
// once for all of a batch's lenses of the design.
std::shared_ptr<const registration::DrawnDepthLevel> DrawnLevel(const Mesh& mesh, size_t k,
                                                                const CheckOptions& options) {
  if (WantsEglRenderer(options) || mesh.NumTriangles() == 0) return nullptr;
  const registration::DepthRegistrationOptions& depth = options.registration.depth_buffer;
  return std::make_shared<const registration::DrawnDepthLevel>(
      registration::DrawDepthLevel(mesh, depth.pixels[k], depth));
}

// Level k through the tessellation cache (a station's second lens of a design, in this process
// or a later one, reads it instead of tessellating again).
CachedTessellation CachedLevel(const ExactSurface& surface, const std::string& sha256,
                               int face_index, const registration::DesignLevels& levels, size_t k,
                               const CheckOptions& options) {
  return CachedTessellate(surface, {sha256, face_index, levels.chords_mm[k]},
                          options.tessellation_cache_dir);
}

// Level k's entries from what the cache gave; its seconds are what it cost here: the
// tessellation, the file read, or 0 from memory.
void PutLevel(const CachedTessellation& c, size_t k, registration::DesignLevels& levels) {
  levels.meshes[k] = c.tessellation->mesh;
  levels.achieved_chords_mm[k] = c.tessellation->achieved_chord_mm;
  levels.seconds[k] = c.source == TessellationSource::kMemory ? 0.0 : c.tessellation->seconds;
}

// Every depth-buffer level (a batch's prepared design).
registration::DesignLevels CachedDesignLevels(const ExactSurface& surface, const std::string& sha256,
                                              int face_index, const CheckOptions& options) {
  const registration::DepthRegistrationOptions& depth = options.registration.depth_buffer;
  depth.Validate();
  registration::DesignLevels levels = UnmadeLevels(depth.chords_mm);
  for (size_t k = 0; k < levels.chords_mm.size(); ++k) {
    PutLevel(CachedLevel(surface, sha256, face_index, levels, k, options), k, levels);
    levels.images[k] = DrawnLevel(levels.meshes[k], k, options);
  }
  return levels;
}

// The measurement as read, and compensated for the registration (stage 2) where the options
// give the probe radius (no point file's comment can change it then): what a check does on a
// second thread while it reads the design. A compensation that fails is left to stage 2, which
// then says why in its turn.
struct EarlyMeasurement {
  MeasuredPoints points;
  std::optional<PointSet> compensated;  // with options.probe_radius_mm, jet_k, exact_max_points
};

EarlyMeasurement ReadEarly(const InputOptions& input_options, const CheckOptions& given) {
  EarlyMeasurement early{ReadMeasuredPoints(input_options), {}};
  if (std::isfinite(given.probe_radius_mm) &&
      early.points.centres.size() >= input_options.min_points) {
    try {
      early.compensated =
          CompensateWithJetNormals(early.points.centres, given.probe_radius_mm, given.jet_k,
                                   given.registration.exact_max_points);
    } catch (...) {  // whatever it was, stage 2 meets it again in its turn, after the inputs' checks
    }
  }
  return early;
}

// Stage 2: the centres compensated for the registration, as the early read did where it used
// the radius, k and thinning resolved, else now.
PointSet SurfaceGuess(EarlyMeasurement& early, const CheckOptions& given,
                      const CheckOptions& options, const CheckInputs& in) {
  if (early.compensated && options.probe_radius_mm == given.probe_radius_mm &&
      options.jet_k == given.jet_k &&
      options.registration.exact_max_points == given.registration.exact_max_points)
    return std::move(*early.compensated);
  return CompensateWithJetNormals(in.centres, options.probe_radius_mm, options.jet_k,
                                  options.registration.exact_max_points);
}

// Stage 9's criteria: the tolerances', then the reference points', the placement's and the lens
// power's, each where it ran.
std::vector<Criterion> AllCriteria(const CheckOptions& options, const CheckResult& r) {
  std::vector<Criterion> all =
      JudgeTolerances(options.tolerances, r.deviation, r.power.stats, r.uncertainty);
  if (r.reference_power)
    all.insert(all.end(), r.reference_power->criteria.begin(), r.reference_power->criteria.end());
  if (r.lens_placement)
    all.insert(all.end(), r.lens_placement->criteria.begin(), r.lens_placement->criteria.end());
  if (r.lens_power)
    for (const auto* list : {&r.lens_power->design_criteria, &r.lens_power->criteria})
      all.insert(all.end(), list->begin(), list->end());
  return all;
}

// The depth-buffer levels made (from the tessellation cache, or tessellated) on a thread of its
// own while the check reads the measurement and guesses the pose: the finest, which always runs,
// at once; the coarser ones once the registration has asked for the levels it runs (after its
// guess the coarse ones may be skipped, registration/depth_registration.h), so that a check makes
// and caches exactly the levels it runs (a later lens that needs the others makes them then).
class BackgroundLevels {
 public:
  BackgroundLevels(std::shared_ptr<const ExactSurface> surface, std::string sha256, int face,
                   const CheckOptions& options)
      : surface_(std::move(surface)), sha256_(std::move(sha256)), face_(face),
        options_(options) {
    levels_ = UnmadeLevels(options.registration.depth_buffer.chords_mm);
    made_.assign(levels_.chords_mm.size(), false);
    wanted_.assign(levels_.chords_mm.size(), true);
    thread_ = std::thread([this] { Run(); });
  }
  BackgroundLevels(const BackgroundLevels&) = delete;
  BackgroundLevels& operator=(const BackgroundLevels&) = delete;
  ~BackgroundLevels() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      wanted_.assign(wanted_.size(), false);  // nothing more is started
      asked_ = true;
    }
    changed_.notify_all();
    thread_.join();
  }

  // The levels `run` names, waited for (the others' meshes as they are, maybe empty); rethrows
  // what the thread threw. Once it returns, the thread writes nothing until the next call (it
  // starts only levels asked for, and all of them are made); a level the thread passed over
  // before it was asked for is made here.
  const registration::DesignLevels* Get(const std::vector<bool>& run) {
    std::unique_lock<std::mutex> lock(mutex_);
    for (size_t k = 0; k < wanted_.size(); ++k) wanted_[k] = k < run.size() && run[k];
    asked_ = true;
    changed_.notify_all();
    const auto all_made = [&] {
      for (size_t k = 0; k < made_.size(); ++k)
        if (wanted_[k] && !made_[k]) return false;
      return true;
    };
    changed_.wait(lock, [&] { return error_ || finished_ || (!busy_ && all_made()); });
    if (error_) std::rethrow_exception(error_);
    if (!all_made()) {  // the thread has finished: nothing else writes
      lock.unlock();
      for (size_t k = 0; k < made_.size(); ++k)
        if (wanted_[k] && !made_[k]) Make(k);
    }
    return &levels_;
  }

 private:
  void Run() {
    const registration::DepthRegistrationOptions& depth = options_.registration.depth_buffer;
    try {
      depth.Validate();
      for (size_t k = levels_.chords_mm.size(); k-- > 0;) {
        {
          // The finest level at once; a coarser one only once the registration has said whether
          // it runs it (after its guess), so that none is made in vain.
          std::unique_lock<std::mutex> lock(mutex_);
          if (k + 1 < levels_.chords_mm.size()) changed_.wait(lock, [&] { return asked_; });
          if (!wanted_[k]) continue;
          busy_ = true;
        }
        Make(k);
        std::lock_guard<std::mutex> lock(mutex_);
        busy_ = false;
        changed_.notify_all();
      }
    } catch (...) {
      std::lock_guard<std::mutex> lock(mutex_);
      error_ = std::current_exception();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    busy_ = false;
    finished_ = true;
    changed_.notify_all();
  }

  // Level k from the cache or tessellated; its entries written under the lock.
  void Make(size_t k) {
    const CachedTessellation c = CachedLevel(*surface_, sha256_, face_, levels_, k, options_);
    std::shared_ptr<const registration::DrawnDepthLevel> image =
        DrawnLevel(c.tessellation->mesh, k, options_);
    std::lock_guard<std::mutex> lock(mutex_);
    PutLevel(c, k, levels_);
    levels_.images[k] = std::move(image);
    made_[k] = true;
  }

  std::shared_ptr<const ExactSurface> surface_;
  std::string sha256_;
  int face_ = 0;
  const CheckOptions& options_;
  std::mutex mutex_;
  std::condition_variable changed_;
  registration::DesignLevels levels_;  // coarse to fine; a mesh is written once, before made_
  std::vector<bool> made_, wanted_;
  std::exception_ptr error_;
  bool asked_ = false;     // Get (or the destructor) has said which levels are wanted
  bool busy_ = false;      // the thread is making a level
  bool finished_ = false;  // the thread has made or passed over every level
  std::thread thread_;
};

// The levels on a second thread, unless the batch's prepared design has them (or the options
// have no depth-buffer stage: then none).
std::unique_ptr<BackgroundLevels> StartLevels(const CheckOptions& options,
                                              const PreparedDesign& prepared) {
  if (prepared.depth_levels || !DepthStageOn(options)) return nullptr;
  return std::make_unique<BackgroundLevels>(prepared.design->surface, prepared.sha256,
                                            prepared.design->face_index, options);
}

// A warning of the check: kept in the result, and logged with the lens it is about (a batch's
// log interleaves many lenses).
void Warn(std::vector<std::string>& warnings, const std::string& lens_id, std::string text) {
  LogWarning("lens ", lens_id, ": ", text);
  warnings.push_back(std::move(text));
}

// Stage 3: initial guess -> depth buffer -> exact refinement. The levels come from the batch, or
// from the background tessellation; the depth images are drawn on the CPU, or (depth_rendering
// egl) by the batch's renderer or the background maker's, on the CPU where EGL gives none.
registration::RegistrationResult RegisterStage(const CheckOptions& options,
                                               const CheckInputs& in,
                                               const PreparedDesign& prepared,
                                               const PointSet& surface_guess,
                                               BackgroundLevels* background_levels,
                                               render::DepthRenderer* renderer,
                                               render::BackgroundRenderSession& own_renderer,
                                               const std::string& lens_id,
                                               std::vector<std::string>& warnings) {
  if (!WantsEglRenderer(options)) {
    renderer = nullptr;  // the CPU rasteriser draws
  } else if (!renderer) {
    try {
      renderer = &own_renderer.Take();
    } catch (const RenderError& e) {
      Warn(warnings, lens_id,
           std::string("no EGL renderer: the depth-buffer images were drawn on the CPU (") +
               e.what() + ")");
    }
  }
  registration::LensRegistrationOptions ro = options.registration;
  ro.depth_buffer_stage = DepthStageOn(options);
  ro.exact = FitOptionsFor(options, in);
  // A fixture says where the lens lies: the registration starts there, so that it ends in the
  // pose nearest the fixture (of a symmetric design's equivalent poses, the made lens's). A
  // fixture that does not put the measurement on the design at all starts nothing: the automatic
  // guess finds the lens, and the placement then reports how far off the fixture is.
  if (in.design_from_machine) {
    if (FixtureOverlapsDesign(*prepared.design->surface, surface_guess.points,
                              *in.design_from_machine)) {
      ro.automatic_initial_guess = false;
      ro.initial_design_from_measurement = *in.design_from_machine;
      LogDebug("registration starts from the fixture's pose");
    } else {
      Warn(warnings, lens_id,
           "the fixture does not put the measured points on the design: the registration "
           "started from its own guess");
    }
  }
  // The levels are waited for only when the depth-buffer stage starts, and only those it runs:
  // the guess runs while the background makes them, the finest first.
  const registration::DesignLevelsSource levels =
      [&](const std::vector<bool>& run) -> const registration::DesignLevels* {
    if (prepared.depth_levels) return prepared.depth_levels.get();
    return background_levels ? background_levels->Get(run) : nullptr;
  };
  registration::RegistrationResult result = registration::RegisterLens(
      *prepared.design->surface, surface_guess.points, ro, renderer, levels);
  // A lens far from where its fixture says (mounted upside down, turned, on the wrong fixture)
  // can leave a fit from the fixture in a wrong minimum: then the registration's own guess is
  // tried too, and the closer fit kept (the placement then says how far off the fixture is).
  if (!ro.automatic_initial_guess &&
      (!result.converged || !(result.residual_rms_um <= kFixtureStartTrustedRmsUm))) {
    ro.automatic_initial_guess = true;
    registration::RegistrationResult own = registration::RegisterLens(
        *prepared.design->surface, surface_guess.points, ro, renderer, levels);
    LogDebug("fit from the fixture: residual RMS ", result.residual_rms_um,
             " um; from the registration's own guess: ", own.residual_rms_um, " um");
    if (own.converged && own.residual_rms_um < result.residual_rms_um) result = std::move(own);
  }
  return result;
}

// The exact fit's options: the check's, with the held components of a fixture (--hold).
registration::ExactRefinementOptions FitOptionsFor(const CheckOptions& o, const CheckInputs& in) {
  registration::ExactRefinementOptions fit = o.registration.exact;
  if (in.design_from_machine && in.hold.Any()) {
    fit.hold = in.hold;
    fit.hold_reference = *in.design_from_machine;
  }
  return fit;
}

metrology::DeviationOptions DeviationOptionsFor(const CheckOptions& o, const CheckInputs& in) {
  return {.probe_radius_mm = o.probe_radius_mm, .aperture_diameter_mm = in.aperture_mm,
          .judged_outline_mm = in.judged_outline_mm, .outlier_sigmas = o.outlier_sigmas,
          .outlier_floor_um = o.outlier_floor_um};
}

// The job stage (issue 30): what the job file gives, and the edged lens's outline as the judged
// area (the inputs stage resolved the PRP it may be placed at).
CheckInputs WithJob(CheckInputs in, const CheckOptions& o, CheckResult& r) {
  if (o.job_file.empty()) return in;
  r.job = JobStage(o, in.prp_mm);
  if (r.job->outline) {
    in.judged_outline_mm = r.job->outline->vertices_mm;
    in.aperture_source = Str("the frame trace of ", r.job->path, " for eye ", r.job->eye, " (",
                             r.job->outline->edge_margin_mm, " mm edge margin, fitting point at ",
                             r.job->fitting_source, ")");
  }
  return in;
}

// Stage 5: coverage of the judged area: the edged lens's outline when the job gives one, else
// the clear aperture disc.
void CoverageStage(const std::vector<Vec2>& covered_xy, const CheckInputs& in,
                   double min_coverage, CheckResult& r) {
  if (in.judged_outline_mm.empty()) {
    r.coverage = ComputeCoverage(covered_xy, {in.aperture_mm, 0.0, min_coverage});
  } else {
    r.coverage = metrology::ComputeOutlineCoverage(covered_xy, in.judged_outline_mm,
                                                   {in.aperture_mm, 0.0, min_coverage});
    r.job->covered_fraction = r.coverage.fraction;
  }
  r.coverage.aperture_source = in.aperture_source;
}

metrology::PowerOptions PowerOptionsFor(const CheckOptions& o) {
  return {.refractive_index = o.refractive_index, .jet_k = o.jet_k,
          .radius_mm = o.power_radius_mm, .site_mm = o.power_site_mm};
}

// The options a check goes on with (the probe radius and index the point file gives, when they
// are auto), kept in the result with where they came from; the reference is r.options.
const CheckOptions& AdoptResolvedOptions(const CheckOptions& given, const CheckInputs& in,
                                         CheckResult& r) {
  ResolvedOptions resolved = ResolvePointFileOptions(given, in.settings, in.source_name);
  r.options = std::move(resolved.options);
  r.probe_radius_source = std::move(resolved.probe_radius_source);
  r.refractive_index_source = std::move(resolved.refractive_index_source);
  // An index the job file set (and nothing after it overrode) is the job's (issue 30).
  if (r.job)
    for (const JobValue& v : r.job->values)
      if (v.option == "refractive_index" && v.kept)
        r.refractive_index_source = Str(r.job->path, "'s ", v.label, " (line ", v.line, ")");
  return r.options;
}

// The final least-squares fit is the registration's last word: its pose, residuals, covariance
// and convergence (an earlier stage's message must not contradict it).
void AdoptFinalFit(const FittedDeviation& fitted, registration::RegistrationResult& reg) {
  const registration::ExactRefinementResult& fit = fitted.fit;
  reg.design_from_measurement = fitted.field.design_from_measurement;
  if (fitted.field.rounds == 0) return;
  reg.residual_rms_um = fit.residual_rms_um;
  reg.residual_max_abs_um = fit.residual_max_abs_um;
  reg.converged = fit.converged;
  reg.termination = fit.converged ? "final least-squares fit converged: " + fit.message
                                  : "final least-squares fit did not converge: " + fit.message;
  reg.standard_uncertainty = fit.standard_uncertainty;
  reg.undetermined = fit.undetermined;
  const Vec6& u = reg.standard_uncertainty;
  LogDebug("final least-squares fit (the figures of result.json): residual RMS ",
           reg.residual_rms_um, " um, standard uncertainty: rotation x y z ", u[0], " ", u[1], " ",
           u[2], " urad, translation x y z ", u[3], " ", u[4], " ", u[5], " um");
}

// The result's counts: off the design, outside the aperture, outliers and used.
void CountPoints(const DeviationField& field, CheckResult& r) {
  for (size_t i = 0; i < field.size(); ++i) {
    if (!std::isfinite(field.deviation_um[i])) ++r.off_design;
    else if (!field.in_aperture[i]) ++r.outside_aperture;
    else if (field.is_outlier[i]) ++r.outliers;
    else ++r.points_used;
  }
}

// The good points' design xy (on the design, not outliers: what covers the aperture), and the
// used points' positions and deviations (in the aperture too: what the statistics use).
struct UsedPoints {
  std::vector<Vec2> covered_xy;
  std::vector<Vec3> positions;
  std::vector<double> deviation_um;
};
UsedPoints UsedPointsOf(const DeviationField& field) {
  UsedPoints u;
  size_t good = 0, used = 0;
  for (size_t i = 0; i < field.size(); ++i) good += field.Good(i), used += field.Used(i);
  u.covered_xy.reserve(good);
  u.positions.reserve(used);
  u.deviation_um.reserve(used);
  for (size_t i = 0; i < field.size(); ++i) {
    if (field.Good(i))
      u.covered_xy.push_back(field.surface_design[i].head<2>());
    if (field.Used(i)) {
      u.positions.push_back(field.surface_design[i]);
      u.deviation_um.push_back(field.deviation_um[i]);
    }
  }
  return u;
}

// True when a power P95 criterion is set and its value is not clear of its limit by its guard
// band (then the noise-only statistics are worth their second pass of the power operator).
bool PowerMayNotPass(const Tolerances& tol, const CheckResult& r) {
  auto near = [&](double value, double limit) {
    return std::isfinite(limit) && !(value <= limit - r.uncertainty.power_dpt);
  };
  return near(r.power.stats.mean_sphere.p95_abs_dpt, tol.mean_sphere_dpt) ||
         near(r.power.stats.cylinder.p95_abs_dpt, tol.cylinder_dpt);
}

// Stage 6: the statistics and the form over the aperture, without outliers. Points outside the
// judged area are not judged, but not silently dropped either: their largest deviation is
// reported, and a warning given when the PV over every point would break the form limit that the
// judged area keeps.
void StatisticsStage(const CheckOptions& options, const CheckInputs& in, const UsedPoints& used,
                     CheckResult& r) {
  r.deviation = ComputeDeviationStats(used.deviation_um);
  r.outside = OutsideJudgedAreaOf(r.field, options.tolerances.pv_um,
                                  in.judged_outline_mm.empty() ? in.aperture_mm : 0.0,
                                  in.aperture_source);
  if (!r.outside.warning.empty()) Warn(r.warnings, r.lens_id, r.outside.warning);
  r.form = ComputeForm(used.positions, used.deviation_um);
}

// Stage 6c: the local noise of the used points' deviations, through the deviation rounds'
// neighbourhoods among them (without the outliers and the points outside the judged area), else
// from the used points' own; then the neighbourhoods are let go (a scanner's million are 36 MB,
// not needed by the power stage, whose peak they would add to).
void LocalNoiseStage(const UsedPoints& used, CheckInputs& in, CheckResult& r) {
  double noise_um = kNaN;
  if (r.field.neighbourhoods) {
    std::vector<uint8_t> used_mask(r.field.size());
    for (size_t i = 0; i < r.field.size(); ++i) used_mask[i] = r.field.Used(i);
    noise_um = metrology::LocalNoiseAmong(*r.field.neighbourhoods, r.field.deviation_um, used_mask);
  }
  r.uncertainty.noise_um =
      std::isnan(noise_um) ? LocalNoise(used.positions, used.deviation_um, 8) : noise_um;
  r.field.neighbourhoods.reset();
  in.read_report.nearest.reset();
}

// Stage 8: the guard bands (expanded, k = 2), and the noise-only power statistics where a power
// criterion would not pass (the local noise is stage 6c's).
void UncertaintyStage(const CheckOptions& options, const ExactSurface& surface,
                      const DeviationField& field,
                      const Eigen::Matrix<double, 6, 6>& pose_covariance, CheckResult& r) {
  r.uncertainty.registration_um = PoseUncertaintyUm(field, pose_covariance);
  r.uncertainty.pv_um = std::isnan(options.uncertainty_um)
                         ? 2.0 * std::hypot(r.uncertainty.noise_um, r.uncertainty.registration_um)
                         : options.uncertainty_um;
  r.uncertainty.rms_um = std::isnan(options.uncertainty_um)
                             ? RmsUncertaintyUm(r.deviation.rms_um, r.uncertainty.noise_um, r.deviation.count)
                             : options.uncertainty_um;
  r.uncertainty.power_dpt = std::isnan(options.power_uncertainty_dpt)
                                ? 2.0 * LocalNoise(r.power.zone_positions, r.power.zone_mean_sphere_dpt, 8)
                                : options.power_uncertainty_dpt;
  if (PowerMayNotPass(options.tolerances, r))
    r.uncertainty.noise_power =
        NoiseOnlyPowerStats(surface, field, PowerOptionsFor(options), r.uncertainty.noise_um);
}

// Stage 7b: power at the reference points and in their zones. With a fixture they are judged
// where the fixture puts them: the made surface at the design's coordinates in the fixture's
// frame (with the best fit's outliers).
void ReferencePowerStage(const CheckOptions& options, const CheckInputs& in,
                         const ExactSurface& surface, const DeviationField& field, CheckResult& r) {
  ReferencePowerOptions ro;
  ro.point_radius_mm = options.reference_radius_mm;
  ro.zone_radius_mm = options.zone_radius_mm;
  ro.standard = options.standard;
  ro.lens_type = options.lens_type;
  std::optional<DeviationField> at_fixture;
  if (in.design_from_machine) {
    at_fixture = DeviationAtPose(surface, in.centres.points, *in.design_from_machine,
                                 DeviationOptionsFor(options, in));
    at_fixture->is_outlier = field.is_outlier;
  }
  r.reference_power =
      ComputeReferencePower(*in.reference_points, surface, at_fixture ? *at_fixture : field,
                            options.refractive_index, ro, &r.corridor, 0.45 * in.aperture_mm);
  r.reference_power->frame = at_fixture ? "fixture" : "best fit";
  for (const std::string& note : r.reference_power->notes) Warn(r.warnings, r.lens_id, note);
}

// --rx-compensated's prescription; its errors name that flag (ParsePrescription's name --rx).
Prescription CompensatedPrescription(const std::string& text) {
  try {
    return ParsePrescription(text);
  } catch (const InvalidInputError& e) {
    const std::string what = e.what();
    throw InvalidInputError("--rx-compensated" +
                            (what.rfind("--rx", 0) == 0 ? what.substr(4) : ": " + what));
  }
}

// The lens-power options' rules between fields (not in CheckOptions::Validate, which checks each
// option alone as every entry point sets it): one other surface, a spherical front carries no
// thickness, and the thickness and the prescription mean nothing without the other surface.
void ValidateLensPowerOptions(const CheckOptions& o) {
  const bool front = !std::isnan(o.front_radius_mm);
  if (front && (!o.other_design_path.empty() || o.other_face))
    throw InvalidInputError("--front-radius-mm and --other-design/--other-face both give the "
                            "lens's other surface: give one");
  if (front && std::isnan(o.centre_thickness_mm))
    throw InvalidInputError("--front-radius-mm needs --centre-thickness-mm (a spherical front "
                            "carries no thickness)");
  if (!HasOtherSurface(o) && !std::isnan(o.centre_thickness_mm))
    throw InvalidInputError("--centre-thickness-mm needs the other surface (--front-radius-mm or "
                            "--other-design)");
  if (!HasOtherSurface(o) && !o.rx.empty())
    throw InvalidInputError("--rx needs the other surface (--front-radius-mm or --other-design): "
                            "the prescription judges the lens's power");
  if (!o.other_design_path.empty() && o.other_design_path == o.design_path && !o.other_face)
    throw InvalidInputError("--other-design is the --design file: name its other face with "
                            "--other-face K");
  if (!HasOtherSurface(o) && !o.rx_compensated.empty())
    throw InvalidInputError("--rx-compensated needs the other surface (--front-radius-mm or "
                            "--other-design): the prescription judges the lens's power");
  if (!HasOtherSurface(o) && (!std::isnan(o.centre_thickness_u_mm) || o.refractive_index_u > 0))
    throw InvalidInputError("--centre-thickness-u-mm and --refractive-index-u need the other "
                            "surface (--front-radius-mm or --other-design)");
  if (!o.rx.empty()) ParsePrescription(o.rx);  // throws naming --rx
  if (!o.rx_compensated.empty()) CompensatedPrescription(o.rx_compensated);
}

// The made back's errors the lens-power grid reads: the check's power field, and with a job's
// edged lens (the judged area) only its points within the outline, the grid spanning the
// outline's circumscribed circle about the design origin (LensPowerInput::aperture_radius_mm).
struct GridErrors {
  std::vector<Vec3> xyz;
  std::vector<double> m, j0, j45;
};
void SetGridErrors(const CheckResult& r, LensPowerInput& lp, GridErrors& kept) {
  lp.surface_errors = SurfaceErrorField{&r.field.surface_design, &r.power.mean_sphere_deviation_dpt,
                                        &r.power.j0_deviation_dpt, &r.power.j45_deviation_dpt};
  lp.aperture_radius_mm = 0.5 * r.coverage.aperture_mm;
  if (!r.job || !r.job->outline) return;
  const Outline& outline = *r.job->outline;
  lp.aperture_radius_mm = 0;
  for (const Vec2& v : outline.vertices_mm) lp.aperture_radius_mm = std::max(lp.aperture_radius_mm, v.norm());
  const std::vector<Vec3>& xyz = r.field.surface_design;
  for (size_t i = 0; i < xyz.size() && i < r.power.mean_sphere_deviation_dpt.size(); ++i) {
    if (!outline.Contains(Vec2(xyz[i].x(), xyz[i].y()))) continue;
    kept.xyz.push_back(xyz[i]);
    kept.m.push_back(r.power.mean_sphere_deviation_dpt[i]);
    kept.j0.push_back(r.power.j0_deviation_dpt[i]);
    kept.j45.push_back(r.power.j45_deviation_dpt[i]);
  }
  lp.surface_errors = SurfaceErrorField{&kept.xyz, &kept.m, &kept.j0, &kept.j45};
}

// Stage 7c: the lens's back vertex power at the reference points from the measured back (its
// errors as ReferencePowerStage fitted them) and the other surface, judged against --rx.
void LensPowerStage(const CheckOptions& options, const PreparedDesign& design, CheckResult& r) {
  if (!r.reference_power)
    throw InvalidInputError(
        "the lens's power (the other surface given) needs --reference-points with a DRP");
  LensPowerInput lp;
  lp.back = design.design->surface.get();
  lp.reference_power = &*r.reference_power;
  lp.other = ReadOtherSurface(options.front_radius_mm, options.other_design_path,
                              options.other_face, *design.design);
  if (!std::isnan(options.centre_thickness_mm)) lp.gauge_thickness_mm = options.centre_thickness_mm;
  lp.thickness_u_mm = options.centre_thickness_u_mm;
  lp.thickness_tolerance_mm = std::isnan(options.thickness_mm) ? 0.3 : options.thickness_mm;
  lp.refractive_index_u = options.refractive_index_u;
  if (r.lens_placement) AdoptFixture(*r.lens_placement, lp);
  lp.prp_mm = Vec2(options.prp_mm[0], options.prp_mm[1]);
  lp.refractive_index = options.refractive_index;
  if (!options.rx.empty()) lp.rx = ParsePrescription(options.rx);
  else if (r.job && r.job->prescription) lp.rx = *r.job->prescription;  // issue 30
  if (!options.rx_compensated.empty())
    lp.rx_compensated = CompensatedPrescription(options.rx_compensated);
  lp.standard = options.standard;
  lp.lens_type = options.lens_type;
  GridErrors kept;
  SetGridErrors(r, lp, kept);
  r.lens_power = ComputeLensPower(lp);
  for (const std::string& note : r.lens_power->notes) LogInfo("lens power: ", note);
}

}  // namespace

namespace {

// Stage 5b: the placement against the fixture (where there is one), and the probe radius the
// ball centres fit best (a warning where it is not the one given).
void PlacementStage(const CheckOptions& options, const CheckInputs& in,
                    const ExactSurface& surface, const FittedDeviation& fitted, CheckResult& r) {
  if (in.design_from_machine)
    r.lens_placement = ComputePlacement(surface, FitOf(fitted.fit), *in.design_from_machine,
                                        PlacementOptionsFor(options, in));
  ProbeRadiusOptions probe_fit;
  probe_fit.max_points = options.registration.exact_max_points;  // a scanner's million: thinned
  r.probe_radius_fit =
      DiagnoseProbeRadius(surface, in.centres.points, r.field.design_from_measurement,
                          options.probe_radius_mm, probe_fit);
  if (!r.probe_radius_fit->warning.empty())
    Warn(r.warnings, r.lens_id, r.probe_radius_fit->warning);
}

}  // namespace

PreparedDesign PrepareDesign(const CheckOptions& options) {
  PreparedDesign p = ReadDesignOnly(options);
  if (DepthStageOn(options))
    p.depth_levels = std::make_shared<const registration::DesignLevels>(
        CachedDesignLevels(*p.design->surface, p.sha256, p.design->face_index, options));
  return p;
}

bool WantsEglRenderer(const CheckOptions& o) {
  return DepthStageOn(o) && o.depth_rendering == DepthRendering::kEgl;
}

CheckResult RunCheck(const CheckOptions& given, const PreparedDesign* prepared,
                     render::DepthRenderer* renderer) {
  CheckResult r;
  r.options = given;
  const Timer total;
  StageClock clock(r);
  try {
    given.Validate();
    ValidateLensPowerOptions(given);
    r.lens_id = given.lens_id.empty() ? DefaultLensId(given.measured_path) : given.lens_id;
    RequireMemoryWithin(given.measured_path, given.max_memory_mb, given.deviations_format);

    // 1. Inputs. Where the options draw through EGL and no batch's renderer is given, the EGL
    //    context is made on another thread while the design and the measurement are read and
    //    compensated (its failure is only heard of in the registration, so a design that cannot
    //    be read is reported alone), and the depth-buffer levels (from the cache or tessellated)
    //    once the design is read.
    render::BackgroundRenderSession own_renderer;
    if (WantsEglRenderer(given) && !renderer) own_renderer.Start();
    // The measurement is read (and, with the option's probe radius, compensated) on another
    // thread while this one reads the design (the design's error, if it has one, is reported
    // alone: the future is waited for and its own dropped).
    const InputOptions input_options = InputOptionsFor(given);
    std::future<EarlyMeasurement> early;
    PreparedDesign own;
    if (!prepared) {
      early = std::async(std::launch::async, [&input_options, &given] {
        return ReadEarly(input_options, given);
      });
      prepared = &(own = ReadDesignOnly(given));
    }
    const std::unique_ptr<BackgroundLevels> background_levels = StartLevels(given, *prepared);
    r.face_index = prepared->design->face_index;
    r.design_surface = prepared->design->surface;
    r.design_sha256 = prepared->sha256;
    r.design_geometry_sha256 = prepared->geometry_sha256;
    clock.Lap("read_design");
    // (After the design's figures are in the result: a measurement that cannot be read leaves
    // them there.)
    EarlyMeasurement measured =
        early.valid() ? early.get() : EarlyMeasurement{ReadMeasuredPoints(input_options), {}};
    CheckInputs in =
        WithJob(ReadCheckInputs(input_options, *prepared, std::move(measured.points)), given, r);
    // From here on the options are those used: the probe radius and index resolved.
    const CheckOptions& options = AdoptResolvedOptions(given, in, r);
    r.measurement_sha256 = in.measurement_sha256;
    r.warnings = in.warnings;
    r.points_read = in.centres.size();
    clock.Lap("read_measurement");

    // 2. Probe compensation with the points' own normals (for the registration only).
    const PointSet surface_guess = SurfaceGuess(measured, given, options, in);
    clock.Lap("probe_compensation");

    // 3. Registration.
    r.registration =
        RegisterStage(options, in, *prepared, surface_guess, background_levels.get(), renderer,
                      own_renderer, r.lens_id, r.warnings);
    own_renderer.Destroy();  // the GL context's memory is not needed after the registration
    const ExactSurface& surface = *prepared->design->surface;
    // 3b. Of a half-turn-symmetric design's two equivalent poses, the fixture's.
    SymmetryTestOptions symmetry;
    symmetry.radius_mm = SymmetryRadiusMm(in);
    if (in.design_from_machine && HasHalfTurnSymmetry(surface, symmetry))
      r.registration.design_from_measurement =
          NearestToFixture(r.registration.design_from_measurement, *in.design_from_machine);
    clock.Lap("registration");

    // 4. Deviation rounds: design-normal compensation, outliers and the ideal fit of the rest.
    FittedDeviation fitted =
        FitDeviation(surface, in.centres.points, r.registration.design_from_measurement,
                     DeviationOptionsFor(options, in), FitOptionsFor(options, in),
                     options.measured_path.string(),
                     metrology::NeighbourhoodsOfAll(in.read_report.nearest,
                                                    in.read_report.nearest_row, in.centres.size()));
    AdoptFinalFit(fitted, r.registration);
    r.field = std::move(fitted.field);
    const DeviationField& field = r.field;
    CountPoints(field, r);
    clock.Lap("deviation");

    // 5. Coverage of the clear aperture, and whether the fit can be a lens on a machine.
    UsedPoints used = UsedPointsOf(field);
    CoverageStage(used.covered_xy, in, options.min_coverage, r);
    used.covered_xy = {};  // the coverage's alone
    r.plausibility = CheckPlausibility(field, in.aperture_mm, !in.design_from_machine);
    r.placement = MachinePlacement(field.design_from_measurement);
    clock.Lap("coverage");

    // 5b. Placement against the fixture; the probe radius the ball centres fit best.
    PlacementStage(options, in, surface, fitted, r);
    clock.Lap("placement");

    // 6. Statistics and form over the aperture, without outliers.
    StatisticsStage(options, in, used, r);
    clock.Lap("statistics");

    // 6b. The form in the lab's language: Zernike terms and ISO 10110-5 figures.
    r.form_language =
        ComputeFormLanguage(used.positions, used.deviation_um, 0.0, options.zernike_order);
    // 6c. The deviations' local noise, for the guard bands of stage 8; the used points' copies
    //     are not needed after it.
    LocalNoiseStage(used, in, r);
    used = {};
    clock.Lap("form_language");

    // 7. Surface power deviation.
    r.power = ComputePowerDeviation(surface, field, PowerOptionsFor(options));
    clock.Lap("surface_power");

    // 7b. Power at the reference points and in their zones, when they were given.
    if (in.reference_points) {
      ReferencePowerStage(options, in, surface, field, r);
      clock.Lap("reference_points");
    }
    // 7c. The lens's power from both surfaces, when the other surface was given.
    if (HasOtherSurface(options)) {
      LensPowerStage(options, *prepared, r);
      clock.Lap("lens_power");
    }

    // 8. Uncertainty: the guard bands (expanded, k = 2); where a power criterion would not
    //    pass, what the noise alone gives (issue 33.2).
    UncertaintyStage(options, surface, field, fitted.fit.covariance, r);

    // 9. Verdict (ISO 14253-1), unless coverage, plausibility or convergence rule one out.
    r.criteria = AllCriteria(options, r);
    DecideVerdict(VerdictGates(r, r.plausibility), r);
    // The measured points go to the result for its per-point files, moved rather than copied
    // (a scanner's million are 32 MB).
    r.centres_measurement = std::move(in.centres.points);
    r.source_lines = std::move(in.centres.source_lines);
    clock.Lap("verdict");
  } catch (const Error& e) {
    r.verdict = Verdict::kError;
    r.reason = e.what();
  } catch (const std::exception& e) {
    r.verdict = Verdict::kError;
    r.reason = std::string("internal error: ") + e.what();
  }
  r.seconds = total.Seconds();
  return r;
}

}  // namespace lensqc::qc
