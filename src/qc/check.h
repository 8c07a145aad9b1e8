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
#include "metrology/point_set_io.h"
#include "nurbs/design.h"
#include "registration/lens_registration.h"

namespace lensqc::render {
class DepthRenderer;
}

namespace lensqc::qc {

inline constexpr double kUnset = std::numeric_limits<double>::quiet_NaN();

// Limits a lens must meet. A NaN limit is not checked. Defaults are stated in the README; names,
// ranges and the entry points that set them are in the options table (qc/options.h).
struct Tolerances {
  double pv_um = 10.0;            // peak-to-valley of the deviation over the aperture
  double rms_um = 2.0;            // RMS of the deviation (root mean square, not std. deviation)
  double mean_sphere_dpt = 0.25;  // 95th percentile of |measured - design| mean sphere, inner aperture
  double cylinder_dpt = 0.25;     // 95th percentile of |measured - design| cylinder, inner aperture

  // Throws InvalidInputError naming the option as the user types it ("--pv-um must be > 0 um or
  // 'off', got -1").
  void Validate() const;
};

// Reads a tolerance file: a JSON object whose keys are the options the table offers there
// (pv_um, rms_um, mean_sphere_dpt, cylinder_dpt, uncertainty_um, power_uncertainty_dpt); null
// disables a limit (or makes an uncertainty estimated). Unknown or repeated keys are errors.
// Throws IoError / InvalidInputError naming the file (and key). ApplyToleranceFile (options.h)
// reads it into whole CheckOptions.
struct ToleranceFile {
  Tolerances tolerances;
  double uncertainty_um = kUnset;
  double power_uncertainty_dpt = kUnset;
};
ToleranceFile ReadToleranceFile(const std::filesystem::path& path, const Tolerances& defaults);

// The registration options a check starts from: the depth-buffer stage renders the design at
// 0.05, 0.01 and 0.002 mm chord (128, 256, 512 px). The exact refinement that follows removes
// the remaining tessellation sag, so finer levels would only cost time (a 0.0002 mm chord PAL
// tessellation takes seconds).
registration::LensRegistrationOptions DefaultCheckRegistration();

// What a check reads and how. Every field but the paths and the lens id is a row of the options
// table (qc/options.h), which gives its name, unit, range and the places it can be set.
struct CheckOptions {
  std::filesystem::path design_path;    // STEP or IGES
  std::filesystem::path measured_path;  // XYZ, CSV or PLY point set
  std::optional<int> face;              // design face; unset: nurbs' selection rule
  metrology::LengthUnit units = metrology::LengthUnit::kMillimetre;  // of the point file
  double probe_radius_mm = 0.0;         // probe ball radius; 0: points are surface points
  double refractive_index = 1.5;        // for surface power
  std::string lens_id;                  // free text for reports; empty: the measurement's name
  Tolerances tolerances;                // limits of the verdict
  double aperture_mm = 0.0;             // clear aperture diameter about the design axis; 0: all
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
                                   // runs the depth-buffer stage (needs EGL)

  // Checks every option against the table's ranges (messages name the option as the user types
  // it) and the registration's own cross-field rules. Throws InvalidInputError.
  void Validate() const;
};

enum class Verdict { kPass, kFail, kIndeterminate, kError };
const char* ToString(Verdict v);

// One criterion of the verdict: value against limit with the guard band U.
struct Criterion {
  std::string name;        // "pv_um", ...
  double value = 0.0;      // measured
  double limit = 0.0;      // tolerance
  double uncertainty = 0;  // expanded uncertainty U (same unit)
  Verdict verdict = Verdict::kPass;  // pass: value <= limit - U; fail: value > limit + U
};

struct DeviationStats {
  size_t count = 0;  // points in the statistics (in aperture, not outliers)
  double rms_um = 0, pv_um = 0, mean_um = 0, std_um = 0, min_um = 0, max_um = 0, p95_abs_um = 0;
};

// Form after removing piston, tilt and a best-fit sphere from the deviation (ISO 10110-5 style).
struct FormStats {
  double sagitta_error_um = 0;   // the fitted sphere term's sag at the aperture edge (signed)
  double irregularity_pv_um = 0;  // PV of what remains
  double irregularity_rms_um = 0;
  double aperture_radius_mm = 0;  // radius of the points used
};

struct PowerStats {
  size_t count = 0;  // points in the inner aperture used
  double mean_sphere_max_abs_dpt = 0, mean_sphere_rms_dpt = 0, mean_sphere_mean_dpt = 0;
  double cylinder_max_abs_dpt = 0, cylinder_rms_dpt = 0, cylinder_mean_dpt = 0;
  // 95th percentiles of |deviation|: what the power criteria judge (the maximum of a noisy
  // field over thousands of points measures the noise's tail more than the lens).
  double mean_sphere_p95_abs_dpt = 0, cylinder_p95_abs_dpt = 0;
};

// The registration expressed in lens terms: how the lens sat on the machine.
struct LensPlacement {
  Vec2 decentration_mm = Vec2::Zero();  // design apex in the machine's xy
  double decentration_norm_mm = 0;
  double tilt_arcmin = 0;        // angle between the design axis and the machine z axis
  double rotation_about_axis_deg = 0;  // twist about the optical axis, (-180, 180]
};

struct CheckResult {
  Verdict verdict = Verdict::kError;
  std::string reason;  // why the lens could not be checked, or what decided the verdict
  std::string lens_id;
  std::string design_sha256, measurement_sha256;
  int face_index = 0;
  size_t points_read = 0, points_used = 0, outliers = 0, outside_aperture = 0, off_design = 0;
  registration::RegistrationResult registration;
  LensPlacement placement;
  DeviationStats deviation;
  FormStats form;
  PowerStats power;
  double noise_um = 0;             // local noise estimate of the deviations (1 sigma)
  double registration_u_um = 0;    // RMS effect of the pose uncertainty on the deviations (1 sigma)
  double uncertainty_um = 0;       // U used for PV and RMS (expanded, k = 2)
  double power_uncertainty_dpt = 0;  // U used for power
  std::vector<Criterion> criteria;
  std::vector<std::string> warnings;  // duplicates, far points, unit suspicion, EGL missing, ...

  // Per measured point (same order as the file).
  std::vector<Vec3> centres_measurement;  // as read (mm, machine frame)
  std::vector<Vec3> surface_design;       // probe-compensated, in the design frame
  std::vector<long> source_lines;
  std::vector<double> deviation_um;       // signed, along the design normal; NaN off the design
  std::vector<uint8_t> is_outlier, in_aperture;
  std::vector<double> design_mean_sphere_dpt, design_cylinder_dpt;
  std::vector<double> measured_mean_sphere_dpt, measured_cylinder_dpt;  // NaN for outliers
  // Measured minus design by the same jet operator (see RunCheck); NaN for outliers.
  std::vector<double> mean_sphere_deviation_dpt, cylinder_deviation_dpt;
  // Power sites used for the power statistics (inner 90 % radius). Power is fitted at the sites
  // (CheckOptions::power_site_mm); the other points carry their cell's site's values.
  std::vector<uint8_t> in_power_zone;
  size_t power_sites = 0;  // jet fits made for the power maps and statistics

  CheckOptions options;  // as resolved
  double seconds = 0;    // whole check
  std::vector<std::pair<std::string, double>> stage_seconds;  // where the time went
};

// A design read, hashed and (for the depth-buffer stage) tessellated once, shared by every check
// of a batch that uses it. Immutable after PrepareDesign; safe to share between threads.
struct PreparedDesign {
  std::shared_ptr<const nurbs::Design> design;  // the file as read with the options' face
  std::string sha256;                           // of the design file
  // The depth-buffer levels at options.registration.depth_buffer.chords_mm; null when the
  // options have no depth-buffer stage.
  std::shared_ptr<const registration::DesignLevels> depth_levels;
};

// Reads options.design_path with options.face, hashes it and tessellates the depth-buffer levels.
// Throws IoError / InvalidInputError (the messages RunCheck would report).
PreparedDesign PrepareDesign(const CheckOptions& options);

// Runs the check. Bad input (unreadable files, invalid options, a measurement that cannot be
// registered) is reported as verdict kError with the reason; it never throws for those.
// `prepared` may hold the design already read (a batch shares it; it must come from
// PrepareDesign with the same design path, face and registration options); `renderer` (its
// context current on this thread) is used for the depth-buffer stage, else one is made here when
// registration.depth_buffer_stage is on.
CheckResult RunCheck(const CheckOptions& options, const PreparedDesign* prepared = nullptr,
                     render::DepthRenderer* renderer = nullptr);

// The resolved options as JSON text (what result.json records under "options"), so that a batch
// can store and hash them.
std::string CheckOptionsJson(const CheckOptions& options);

// SHA-256 of bytes as lowercase hex.
std::string Sha256Hex(std::string_view bytes);

// Writes report.png, result.json and deviations.csv into `dir` (created), each atomically; for an
// error result only result.json. Throws IoError.
void WriteCheckOutputs(const CheckResult& result, const std::filesystem::path& dir);

// SHA-256 of a file as lowercase hex. Throws IoError.
std::string Sha256File(const std::filesystem::path& path);

// Exit code of a result: 0 pass, 1 fail or indeterminate, 2 error.
int ExitCode(const CheckResult& result);

}  // namespace lensqc::qc
