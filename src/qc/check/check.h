// The per-lens QC check, the product's main job:
//   read design + measurement -> probe compensation -> registration (initial guess, depth buffer,
//   exact refinement) -> deviation from the exact design -> outliers -> statistics, form, power
//   deviation -> verdict (ISO 14253-1 guard bands).
// RunCheck never writes files; WriteCheckOutputs does (report.png, result.json, deviations.csv).
#pragma once

#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/exact_surface.h"
#include "core/rigid3.h"
#include "metrology/deviation_field.h"
#include "metrology/point_set_io.h"
#include "metrology/power_deviation.h"
#include "nurbs/design.h"
#include "core/iso10110_5.h"
#include "core/zernike.h"
#include "qc/check/job_stage.h"
#include "qc/check/lens_power_stage.h"
#include "qc/lens/criteria.h"
#include "qc/lens/placement.h"
#include "qc/lens/reference_points.h"
#include "qc/lens/standards.h"
#include "registration/lens_registration.h"

namespace lensqc::render {
class DepthRenderer;
}

namespace lensqc::qc {

inline constexpr double kUnset = std::numeric_limits<double>::quiet_NaN();

// The metrology stages' outputs, which the check's result is composed of.
using metrology::Coverage;
using metrology::DeviationField;
using metrology::DeviationStats;
using metrology::FormStats;
using metrology::PowerField;
using metrology::PowerStats;
using metrology::PowerSummary;

// Limits a lens must meet. A NaN limit is not checked. Defaults are in docs/options.md; names,
// ranges and the entry points that set them are in the options table (qc/check/options.h).
struct Tolerances {
  double pv_um = 10.0;            // peak-to-valley of the deviation over the aperture
  double rms_um = 2.0;            // RMS of the deviation (root mean square, not std. deviation)
  double mean_sphere_dpt = 0.25;  // 95th percentile of |measured - design| mean sphere, inner aperture
  double cylinder_dpt = 0.25;     // 95th percentile of |measured - design| cylinder, inner aperture

  // Throws InvalidInputError naming the option as the user types it ("--pv-um must be > 0 um or
  // 'off', got -1").
  void Validate() const;
};

// Reads a tolerance file: a JSON object whose keys are the options the options table offers
// there (the rows with kToleranceFile in options.cc; `lensqc tables tolerances` lists them, so
// no list is kept here); null disables a limit (or makes an uncertainty estimated). Unknown or
// repeated keys are errors. Throws IoError / InvalidInputError naming the file (and key). The
// result holds the deviation and power limits and their uncertainties; the placement limits the
// file may also set reach a check through ApplyToleranceFile (options.h), which reads the file
// into whole CheckOptions.
struct ToleranceFile {
  Tolerances tolerances;
  double uncertainty_um = kUnset;
  double power_uncertainty_dpt = kUnset;
};
ToleranceFile ReadToleranceFile(const std::filesystem::path& path, const Tolerances& defaults);

// The registration options a check starts from: the depth-buffer stage renders the design at
// 0.05, 0.01 and 0.002 mm chord (128, 256, 512 px). The exact refinement that follows removes
// the remaining tessellation sag, so finer levels would only cost time (a 0.0002 mm chord PAL
// tessellation takes seconds). The two coarse levels stop at 30 times the finest level's step
// tolerance (30 urad, 15 um): the finest level then needs 200 evaluations in all instead of 510,
// and the depth-buffer stage alone stays within 1.1-1.3 um of the ideal fit (LensAccuracy).
registration::LensRegistrationOptions DefaultCheckRegistration();

// The per-point output of a check (issue 31): deviations.csv (text, every column), deviations.ply
// (binary little-endian PLY: x y z and the same columns as vertex properties, which CloudCompare
// and MeshLab open), both, or auto: the PLY above kDeviationsPlyAbovePoints points, else the CSV.
enum class DeviationsFormat { kCsv, kPly, kBoth, kAuto };
constexpr size_t kDeviationsPlyAbovePoints = 200000;
const char* ToString(DeviationsFormat format);
// "csv", "ply", "both", "auto"; throws InvalidInputError otherwise.
DeviationsFormat ParseDeviationsFormat(const std::string& text);
// Which files a check of `points` points writes: {csv, ply}.
struct DeviationsFiles {
  bool csv = true, ply = false;
};
DeviationsFiles DeviationsFilesFor(DeviationsFormat format, size_t points);

// Who draws the depth-buffer stage's three design images: the CPU rasteriser (the same pixels
// and depths as Mesa's llvmpipe to float rounding, tests/render; no GPU context to open, which
// costs a 2-core machine about 0.1 s a process), or the EGL renderer (a GPU through the device
// platform, else llvmpipe); an EGL context that cannot be had falls back to the CPU, with a
// warning. The registration's result is the same either way (tests/qc).
enum class DepthRendering { kSoftware, kEgl };
const char* ToString(DepthRendering rendering);
// "software", "egl"; throws InvalidInputError otherwise.
DepthRendering ParseDepthRendering(const std::string& text);

// What a check reads and how. Every field but the paths and the lens id is a row of the options
// table (qc/check/options.h), which gives its name, unit, range and the places it can be set.
struct CheckOptions {
  std::filesystem::path design_path;    // STEP or IGES
  std::filesystem::path measured_path;  // XYZ, CSV or PLY point set
  std::optional<int> face;              // design face; unset: nurbs' selection rule
  metrology::LengthUnit units = metrology::LengthUnit::kMillimetre;  // of the point file
  // Probe ball radius; 0: the points are surface points. NaN (auto): the point file's
  // `probe_radius_mm` comment, else 0. A check resolves it (CheckResult::options holds the value
  // used, CheckResult::probe_radius_source says where it came from).
  double probe_radius_mm = kUnset;
  // Refractive index for surface power. NaN (auto): the point file's `refractive_index`
  // comment, else kDefaultIndex (core/power.h).
  double refractive_index = kUnset;
  std::string lens_id;                  // free text for reports; empty: DefaultLensId
  // Folder where the design's depth-buffer tessellations are kept between processes
  // (qc/check/tessellation_cache.h); empty: this process's memory only. Not an option of the table:
  // where a mesh is cached changes no result. The command line's default is
  // DefaultTessellationCacheDir().
  std::filesystem::path tessellation_cache_dir;
  Tolerances tolerances;                // limits of the verdict
  double aperture_mm = 0.0;             // clear aperture diameter about the design axis; 0: the
                                        // design's (DesignApertureMm)
  double min_coverage = 0.9;            // least fraction of the aperture's area the points must
                                        // cover (within their spacing) for a verdict, (0, 1]
  double uncertainty_um = kUnset;       // expanded (k = 2) uncertainty of PV and RMS; NaN: auto
  double power_uncertainty_dpt = kUnset;  // expanded uncertainty of power deviation; NaN: auto
  double outlier_sigmas = 5.0;          // |d - median| > this * 1.4826 MAD is an outlier (>= 3)
  double outlier_floor_um = 1.0;        // ... and also more than this from the median, um
  int jet_k = 25;                       // least neighbours of a curvature fit (normals, power)
  double power_radius_mm = 2.5;         // surface power is fitted over this radius (a 5 mm zone,
                                        // like a lens mapper's aperture), whatever the density
  double power_site_mm = 0.5;           // power is fitted once per cell of this size (dense
                                        // scans); a sparser raster keeps every point (> 0)
  registration::LensRegistrationOptions registration =
      DefaultCheckRegistration();  // stages and their options; registration.depth_buffer_stage
                                   // runs the depth-buffer stage
  DepthRendering depth_rendering = DepthRendering::kSoftware;  // who draws its images
  // The lab's form language (issue 15): the deviation as Zernike terms (ANSI Z80.28 / OSA j).
  int zernike_order = 8;                // highest radial order fitted (6..20; 8: 45 terms)
  // Power at the lens's reference points (issue 14); all unset: no reference-point criteria.
  std::filesystem::path reference_points_path;  // {"DRP": [x, y], ...} (mm, design frame)
  LensType lens_type = LensType::kSingleVision;  // selects the standard's tables
  Standard standard = Standard::kAnsiZ80_1_2015;  // the tolerance tables judged against
  double reference_radius_mm = 4.0;     // disc each reference point's power error is fitted over
  double zone_radius_mm = 5.0;          // zones around DRP and NRP whose maxima are judged
  // Placement against a fixture (issue 13); no fixture: no placement figures or criteria.
  std::filesystem::path fixture_path;   // {"design_from_machine": 4x4} (mm)
  std::string hold;                     // "rx,ry,rz,tx,ty,tz" subset held at the fixture's values
  std::vector<double> prp_mm = {0.0, 0.0};  // prism reference point [x, y] (mm, design frame)
  // Placement limits; NaN ("off") disables one. axis_deg 0: the ANSI Z80.1-2015 axis table by
  // the design's cylinder at the PRP (none below 0.12 D).
  double axis_deg = 0.0;
  double prism_dpt = 0.33;              // prism at the PRP, prism dioptres
  double decentration_mm = 1.0;         // |decentration| of the design origin
  double thickness_mm = 0.3;            // |thickness error| at the PRP
  // The lens's power from both surfaces (issue 29, docs/lens-power.md): the design's face is the
  // back (make-sample --side back's frame); the other surface a sphere of this radius (mm, lens
  // convention: > 0 convex seen from the front; NaN: none, no lens-power stage).
  double front_radius_mm = kUnset;
  // Or the other surface from a design file (STEP, IGES, DCS .sdf) in the design files' one lens
  // coordinate system; other_face: its face (unset: the selection rule), or without
  // other_design_path the face of design_path that is the other surface (a solid, two faces).
  std::filesystem::path other_design_path;
  std::optional<int> other_face;
  // The made lens's centre thickness at the PRP (a gauge's); unset: the design files' (plus the
  // fixture's thickness error under a fixture); needed with front_radius_mm.
  double centre_thickness_mm = kUnset;
  // The standard uncertainty (k = 1, mm) of the made lens's thickness at the PRP; unset (auto):
  // 0.01 mm with a gauge (a lens thickness gauge's), the fixture's thickness error u under a
  // fixture, else the placement's thickness tolerance (thickness_mm) / sqrt 3 (the made lens
  // anywhere within it). Propagated into the lens power's u (docs/lens-power.md).
  double centre_thickness_u_mm = kUnset;
  // The standard uncertainty (k = 1) of the refractive index in the lens's power; 0: the index
  // taken as exact (the material's stated value).
  double refractive_index_u = 0.0;
  std::string rx;  // "SPH CYL AX [ADD]" (ParsePrescription); "": the power is not judged
  // The compensated prescription the lab's software computed for the as-worn position (freeform):
  // when given, the lens's power (design and made) is judged against it instead of rx / the
  // job's; "": none.
  std::string rx_compensated;
  // The lab's job (issue 30, docs/job-files.md): a VCA DCS job file read for one eye. An entry
  // point applies it first (ApplyJobFile, qc/check/job_stage.h: job id, index, lens type); the
  // check records its prescription and judges the edged lens (the frame trace placed at the
  // fitting position, grown by the edge margin) instead of the clear aperture.
  std::filesystem::path job_file;       // empty: no job file
  std::string eye;                      // "R" or "L"; "": the eye the job's DO names
  std::vector<double> fitting_mm;       // the design's fitting point [x, y] (mm, design frame)
                                        // the trace is placed at; empty: the PRP
  double edge_margin_mm = 1.0;          // the judged outline's growth beyond the trace (mm, >= 0)
  // Who and where (issue 19): free text recorded with the check (history, summaries,
  // result.json); "" when not given. They never change a figure, so they are not part of the
  // history key.
  std::string station;                  // the measuring station
  std::string operator_name;            // who measured
  std::string job;                      // the lab's job or order number
  std::string generator;                // the generator (machine) that cut the surface
  // The per-point output (deviations.csv, deviations.ply, both, or auto by the point count).
  // Not part of the history key's figures, but of its options: another format is other files.
  DeviationsFormat deviations_format = DeviationsFormat::kCsv;
  // A point file whose check would need more memory than this (MiB, estimated from its point
  // count before it is read: qc/check/memory_estimate.h) is refused, an error verdict, not an
  // out-of-memory kill; 0: no limit. A batch with --jobs N may hold N such lenses at once.
  int max_memory_mb = 0;

  // Checks every option against the table's ranges (messages name the option as the user types
  // it) and the registration's own cross-field rules. Throws InvalidInputError.
  void Validate() const;
};

// Whether the registration can be a lens lying on a measuring machine.
struct Plausibility {
  bool plausible = true;
  double on_design_fraction = kUnset;  // points whose foot point lies inside the design
  double origin_offset_mm = kUnset;    // design origin to the used points' centroid, design xy
  double origin_limit_mm = kUnset;     // a quarter of the aperture radius
  std::string reason;                  // why not, in words; empty when plausible
};

// The registration expressed in lens terms: how the lens sat on the machine.
struct LensPlacement {
  Vec2 decentration_mm = Vec2::Zero();  // design apex in the machine's xy
  double decentration_norm_mm = 0;
  double tilt_arcmin = 0;        // angle between the design axis and the machine z axis
  double rotation_about_axis_deg = 0;  // twist about the optical axis, (-180, 180]
};

// The measured points outside the judged area (the clear aperture): not judged, but counted,
// with their largest deviation, and a warning when they would break the PV limit.
struct OutsideJudgedArea {
  size_t count = 0;                    // on the design, not outliers, outside the aperture
  double max_abs_deviation_um = kUnset;  // largest |deviation| among them; NaN when none
  double pv_all_um = kUnset;           // PV over every good point, inside and outside
  std::string warning;                 // empty unless pv_all_um exceeds the PV limit
};

// The form in the lab's language (issue 15): the deviation's Zernike fit (um) and ISO 10110-5
// figures over the statistics aperture, without outliers. A point set that cannot determine them
// (too few points, not spread over the disk) leaves them unset with the reason in `note`: that
// is a missing figure, not a failed check.
struct FormLanguage {
  std::optional<ZernikeFit> zernike;
  std::optional<Iso10110Figures> iso10110;
  std::string note;
};

// The guard bands of the verdict (ISO 14253-1) and what they come from.
struct UncertaintyBudget {
  double noise_um = kUnset;          // local noise estimate of the deviations (1 sigma)
  double registration_um = kUnset;   // RMS effect of the pose uncertainty on the deviations
  double pv_um = kUnset;             // U used for PV (expanded, k = 2)
  double rms_um = kUnset;            // U used for RMS (expanded, k = 2): see RmsUncertaintyUm
  double power_dpt = kUnset;         // U used for power (expanded, k = 2)
  // The power statistics of a lens with no power error at this noise (NoiseOnlyPowerStats),
  // computed when a power criterion did not pass; unset (count 0) otherwise.
  PowerStats noise_power;
};

struct CheckResult {
  Verdict verdict = Verdict::kError;
  std::string reason;  // why the lens could not be checked, or what decided the verdict
  std::string lens_id;
  std::string design_sha256, measurement_sha256;
  std::string design_geometry_sha256;  // PreparedDesign::geometry_sha256
  // Where options.probe_radius_mm and options.refractive_index came from, in words ("the
  // option", "measured.xyz's probe_radius_mm comment", "the default").
  std::string probe_radius_source, refractive_index_source;
  int face_index = 0;
  size_t points_read = 0, points_used = 0, outliers = 0, outside_aperture = 0, off_design = 0;
  registration::RegistrationResult registration;
  LensPlacement placement;
  Coverage coverage;
  Plausibility plausibility;
  DeviationStats deviation;
  OutsideJudgedArea outside;
  FormStats form;
  UncertaintyBudget uncertainty;
  std::vector<Criterion> criteria;
  std::vector<std::string> warnings;  // duplicates, far points, unit suspicion, EGL missing, ...

  // The measurement as read, per point (the order of the file).
  std::vector<Vec3> centres_measurement;  // mm, machine frame
  std::vector<long> source_lines;
  // The stages' own outputs, per point in the same order: the deviation from the exact design at
  // the final pose (probe-compensated points in the design frame, foot points, outliers, the
  // aperture), and the surface power against the design's by one jet operator (NaN for
  // outliers; its statistics are what the power criteria judge).
  DeviationField field;
  PowerField power;

  FormLanguage form_language;  // issue 15
  // Placement against the fixture (issue 13), when one was given.
  std::optional<Placement> lens_placement;
  // The probe radius the ball centres fit best, against the one given (issue 13).
  std::optional<ProbeRadiusDiagnostic> probe_radius_fit;
  // Power at the reference points (issue 14), when reference points were given; for a
  // progressive lens also the corridor profile along the meridian through FC (or DRP).
  std::optional<ReferencePowerResult> reference_power;
  std::optional<reports::CorridorProfile> corridor;
  // The lens's back vertex power at the reference points (issue 29), with --front-radius-mm.
  std::optional<LensPowerResult> lens_power;
  // What the check took from the job file (issue 30), with the edged lens's outline, when one
  // was given.
  std::optional<JobResult> job;
  // The design surface checked against (for outputs that need it: the correction grid).
  std::shared_ptr<const ExactSurface> design_surface;

  CheckOptions options;  // as resolved
  double seconds = 0;    // whole check
  std::vector<std::pair<std::string, double>> stage_seconds;  // where the time went
};

// A design read, hashed and (for the depth-buffer stage) tessellated once, shared by every check
// of a batch that uses it. Immutable after PrepareDesign; safe to share between threads.
struct PreparedDesign {
  std::shared_ptr<const nurbs::Design> design;  // the file as read with the options' face
  std::string sha256;                           // of the design file
  // Of the face's geometry (GeometrySha256): the same for two files that differ only in their
  // headers (a CAD system's timestamp), so the plant groups lenses by the design they are.
  std::string geometry_sha256;
  // The depth-buffer levels at options.registration.depth_buffer.chords_mm; null when the
  // options have no depth-buffer stage.
  std::shared_ptr<const registration::DesignLevels> depth_levels;
};

// Reads options.design_path with options.face, hashes it and tessellates the depth-buffer levels
// (or takes them from the tessellation cache: memory, then options.tessellation_cache_dir).
// Throws IoError / InvalidInputError (the messages RunCheck would report).
PreparedDesign PrepareDesign(const CheckOptions& options);

// Runs the check. Bad input (unreadable files, invalid options, a measurement that cannot be
// registered) is reported as verdict kError with the reason; it never throws for those.
// `prepared` may hold the design already read (a batch shares it; it must come from
// PrepareDesign with the same design path, face and registration options); `renderer` (its
// context current on this thread) draws the depth-buffer stage's images where the options want
// EGL (WantsEglRenderer), else one is made here; with depth_rendering software the CPU draws.
bool WantsEglRenderer(const CheckOptions& options);
CheckResult RunCheck(const CheckOptions& options, const PreparedDesign* prepared = nullptr,
                     render::DepthRenderer* renderer = nullptr);

// The resolved options as JSON text (what result.json records under "options"), so that a batch
// can store and hash them.
std::string CheckOptionsJson(const CheckOptions& options);

// The lens-level figures by name for summaries and the history (form language, reference
// points, placement): flat (name, value) pairs, NaN where not determined; empty when the stages
// did not run.
std::vector<std::pair<std::string, double>> CheckFigureColumns(const CheckResult& result);

// Whether the check has the lens's other surface (--front-radius-mm, --other-design or
// --other-face), and so judges the lens's power (issue 29).
bool HasOtherSurface(const CheckOptions& options);

// SHA-256 of bytes as lowercase hex.
std::string Sha256Hex(std::string_view bytes);

// SHA-256 of a face's geometry: its points on a 33 x 33 grid over the parameter domain (those
// inside the trimming, then the trimming's membership of every grid point), rounded to 1 nm.
// Two files holding one surface give one hash whatever their headers say; a surface changed by
// more than a nanometre anywhere on the grid gives another.
std::string GeometrySha256(const ExactSurface& surface);

// Writes report.png, result.json and deviations.csv into `dir` (created), each atomically; for an
// error result only result.json. Throws IoError.
void WriteCheckOutputs(const CheckResult& result, const std::filesystem::path& dir);

// SHA-256 of a file as lowercase hex. Throws IoError.
std::string Sha256File(const std::filesystem::path& path);

// SHA-256 of bytes handed over piece by piece (a reader's PointSetReadOptions::on_bytes): the
// hash of exactly what was parsed, without reading the file twice.
class Sha256Stream {
 public:
  Sha256Stream();  // throws IoError when SHA-256 is not available
  ~Sha256Stream();
  Sha256Stream(const Sha256Stream&) = delete;
  Sha256Stream& operator=(const Sha256Stream&) = delete;
  void Update(std::string_view bytes);
  std::string Hex();  // of every byte so far, as lowercase hex; once

 private:
  struct Context;
  std::unique_ptr<Context> context_;
};

// Exit code of a result: 0 pass, 1 fail or indeterminate, 2 error.
int ExitCode(const CheckResult& result);

}  // namespace lensqc::qc
