#include "qc/check/options.h"

#include <charconv>
#include <cmath>
#include <map>
#include <system_error>

#include "core/errors.h"
#include "core/log.h"
#include "metrology/point_set_io.h"
#include "qc/lens/json_io.h"
#include "registration/exact_refinement.h"
#include "registration/optimiser.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A row's field by its member path inside CheckOptions; the unary + makes the capture-less lambda
// a plain function pointer, whose type (double&, int&, ...) picks the variant's alternative.
#define Field(member) OptionField(+[](CheckOptions & o) -> auto& { return o.member; })

constexpr unsigned kAll = kCommandLine | kManifest;
constexpr unsigned kLimit = kCommandLine | kManifest | kToleranceFile;

// The rows, one option each (kept one row per option for reading: no automatic formatting).
// clang-format off
// Rows: the lens and the measurement.
std::vector<OptionSpec> LensRows() {
  return {
      {"face", {}, "", "K", Field(face), AtLeast(0), "auto", kAll,
       "design face (0-based) instead of the selection rule"},
      {"units", {}, "", "U",
       OptionChoice{{"mm", "um", "µm", "m"},
                    [](const CheckOptions& o) { return std::string(metrology::UnitName(o.units)); },
                    [](CheckOptions& o, const std::string& s) {
                      o.units = metrology::ParseLengthUnit(s);
                    }},
       {}, "", kAll, "unit of the measured coordinates"},
      {"probe_radius_mm", {"probe-radius"}, "mm", "MM", Field(probe_radius_mm), AtLeast(0), "auto",
       kAll, "probe ball radius (0: surface points; auto: the point file's probe_radius_mm, else 0)"},
      {"refractive_index", {"index"}, "", "N", Field(refractive_index), Open(1, 3), "auto", kAll,
       "refractive index for surface power (auto: the point file's refractive_index, else 1.5)"},
      {"aperture_mm", {}, "mm", "D", Field(aperture_mm), AtLeast(0), "", kAll,
       "clear aperture diameter about the design axis (0: the point file's aperture_mm, else the design's)"},
      {"min_coverage", {}, "", "F", Field(min_coverage), LeftOpen(0, 1), "", kAll,
       "least fraction of the clear aperture the points must cover for a verdict"},
      {"reference_points", {}, "", "FILE", Field(reference_points_path), {}, "", kCommandLine | kManifest,
       "JSON {\"DRP\": [x, y], \"NRP\": ..., \"PRP\": ..., \"FC\": ...} (mm, design frame)"},
      {"fixture", {}, "", "FILE", Field(fixture_path), {}, "", kCommandLine | kManifest,
       "JSON {\"design_from_machine\": 4x4} where the design sits on the machine (placement)"},
      {"hold", {}, "", "DOFS", Field(hold), {}, "", kAll,
       "hold rx,ry,rz,tx,ty,tz (any subset) at the fixture's values in the fit (needs --fixture)"},
      {"prp_mm", {"prp"}, "mm", "X,Y", Field(prp_mm), {}, "", kCommandLine,
       "prism reference point in the design frame"},
      {"lens_type", {}, "", "T",
       OptionChoice{{"single-vision", "progressive"},
                    [](const CheckOptions& o) { return std::string(ToString(o.lens_type)); },
                    [](CheckOptions& o, const std::string& s) { o.lens_type = ParseLensType(s); }},
       {}, "", kAll, "lens type: selects the standard's power tables"},
      {"standard", {}, "", "S",
       OptionChoice{{"ansi-z80.1-2015", "iso-21987-2017"},
                    [](const CheckOptions& o) { return std::string(ToString(o.standard)); },
                    [](CheckOptions& o, const std::string& s) { o.standard = ParseStandard(s); }},
       {}, "", kAll, "power tolerances at the reference points from this standard"},
      {"front_radius_mm", {}, "mm", "R", Field(front_radius_mm), Closed(-10000, 10000), "none",
       kAll, "the lens's spherical front (+: convex, apex on the axis): judge the lens's power, the "
       "design being the back"},
      {"other_design", {}, "", "FILE", Field(other_design_path), {}, "", kCommandLine | kManifest,
       "the lens's other surface (STEP, IGES, .sdf) in the design's coordinates: judge the lens's power"},
      {"other_face", {}, "", "K", Field(other_face), AtLeast(0), "none", kAll,
       "face of --other-design (or, without it, of --design) that is the lens's other surface"},
      {"centre_thickness_mm", {}, "mm", "T", Field(centre_thickness_mm), Closed(0.1, 30), "none",
       kAll,
       "the made lens's centre thickness at the PRP (needed with --front-radius-mm; else the design's)"},
      {"centre_thickness_u_mm", {}, "mm", "U", Field(centre_thickness_u_mm), Closed(0, 5), "auto",
       kAll, "standard uncertainty of that thickness (auto: 0.01 a gauge's, the fixture's, or "
       "--thickness-mm / sqrt 3)"},
      {"refractive_index_u", {}, "", "U", Field(refractive_index_u), Closed(0, 0.1), "", kAll,
       "standard uncertainty of the refractive index in the lens's power (0: the index as given)"},
      {"rx", {}, "", "\"SPH CYL AX [ADD]\"", Field(rx), {}, "", kAll,
       "prescription the lens's power is judged against (minus or plus cylinder)", 40},
      {"rx_compensated", {}, "", "\"SPH CYL AX [ADD]\"", Field(rx_compensated), {}, "", kAll,
       "the lab's compensated (as-worn) prescription: the lens's power is judged against it", 40},
      {"job_file", {}, "", "FILE", Field(job_file), {}, "", kAll,
       "VCA DCS job file: job id, index, lens type, prescription and the frame trace as the judged "
       "area (docs/job-files.md)"},
      {"eye", {}, "", "E",
       OptionChoice{{"do", "R", "L"},
                    [](const CheckOptions& o) { return o.eye.empty() ? std::string("do") : o.eye; },
                    [](CheckOptions& o, const std::string& s) { o.eye = s == "do" ? "" : s; }},
       {}, "", kAll, "the job file's eye: R, L, or do (the one the job's DO names)"},
      {"fitting_mm", {}, "mm", "X,Y", Field(fitting_mm), {}, "prp", kCommandLine,
       "the design's fitting point the frame trace is placed at (design frame; default: the PRP)"},
      {"edge_margin_mm", {}, "mm", "MM", Field(edge_margin_mm), Closed(0, 10), "", kAll,
       "growth of the frame trace's outline for the judged area"},
  };
}

// Rows: who and where, free text recorded with the check (never part of the history key).
constexpr size_t kNameChars = 64;
std::vector<OptionSpec> RecordRows() {
  return {
      {"station", {}, "", "NAME", Field(station), {}, "", kAll,
       "measuring station, recorded in the history and the summaries", kNameChars},
      {"operator", {}, "", "NAME", Field(operator_name), {}, "", kAll,
       "who measured, recorded in the history and the summaries", kNameChars},
      {"job", {}, "", "ID", Field(job), {}, "", kAll,
       "the lab's job or order number, recorded in the history and the summaries", kNameChars},
      {"generator", {}, "", "NAME", Field(generator), {}, "", kAll,
       "generator that cut the surface, recorded in the history and the summaries", kNameChars},
  };
}

// Rows: tolerances and uncertainty.
std::vector<OptionSpec> ToleranceRows() {
  return {
      {"pv_um", {}, "um", "L", Field(tolerances.pv_um), Above(0), "off", kLimit,
       "PV tolerance of the deviation"},
      {"rms_um", {}, "um", "L", Field(tolerances.rms_um), Above(0), "off", kLimit,
       "RMS tolerance of the deviation"},
      {"mean_sphere_dpt", {"sphere-dpt"}, "D", "L", Field(tolerances.mean_sphere_dpt), Above(0),
       "off", kLimit, "tolerance of the mean sphere deviation (95th percentile of |dev.|)"},
      {"cylinder_dpt", {}, "D", "L", Field(tolerances.cylinder_dpt), Above(0), "off", kLimit,
       "tolerance of the cylinder deviation (95th percentile of |dev.|)"},
      {"axis_deg", {}, "deg", "L", Field(axis_deg), AtLeast(0), "off", kLimit,
       "axis tolerance of the placement (0: the ANSI Z80.1-2015 table by the design's cylinder)"},
      {"prism_dpt", {}, "D", "L", Field(prism_dpt), Above(0), "off", kLimit,
       "prism tolerance at the PRP, prism dioptres"},
      {"decentration_mm", {}, "mm", "L", Field(decentration_mm), Above(0), "off", kLimit,
       "decentration tolerance of the design origin"},
      {"thickness_mm", {}, "mm", "L", Field(thickness_mm), Above(0), "off", kLimit,
       "thickness error tolerance at the PRP"},
      {"uncertainty_um", {}, "um", "U", Field(uncertainty_um), AtLeast(0), "auto", kLimit,
       "expanded (k = 2) uncertainty of PV and RMS"},
      {"power_uncertainty_dpt", {}, "D", "U", Field(power_uncertainty_dpt), AtLeast(0), "auto",
       kLimit, "expanded (k = 2) uncertainty of the power deviations"},
  };
}

// Rows: analysis.
std::vector<OptionSpec> AnalysisRows() {
  return {
      {"outlier_sigmas", {}, "", "K", Field(outlier_sigmas), AtLeast(3), "", kAll,
       "outlier rule: |d - median of its 8 neighbours| > K robust sigmas (and > the floor); K "
       "grows where so many points would put noise alone beyond it (Chauvenet)"},
      {"outlier_floor_um", {}, "um", "U", Field(outlier_floor_um), AtLeast(0), "", kAll,
       "an outlier is also more than this from the median"},
      {"jet_k", {}, "", "N", Field(jet_k), AtLeast(10), "", kAll,
       "least neighbours of a curvature fit (normals, power)"},
      {"power_radius_mm", {}, "mm", "MM", Field(power_radius_mm), AtLeast(0), "", kAll,
       "surface power is fitted over this radius"},
      {"power_site_mm", {}, "mm", "MM", Field(power_site_mm), Above(0), "", kAll,
       "power is fitted once per cell of this size (a sparser raster keeps every point)"},
      {"zernike_order", {}, "", "N", Field(zernike_order), Closed(6, 20), "", kAll,
       "highest radial order of the deviation's Zernike fit (8: 45 terms)"},
      {"reference_radius_mm", {}, "mm", "MM", Field(reference_radius_mm), LeftOpen(0, 10), "", kAll,
       "radius of the disc a reference point's power error is fitted over (a cubic of the deviations)"},
      {"zone_radius_mm", {}, "mm", "MM", Field(zone_radius_mm), LeftOpen(0, 20), "", kAll,
       "radius of the zones around DRP and NRP whose largest power errors are judged"},
      {"deviations_format", {}, "", "F",
       OptionChoice{{"csv", "ply", "both", "auto"},
                    [](const CheckOptions& o) { return std::string(ToString(o.deviations_format)); },
                    [](CheckOptions& o, const std::string& s) {
                      o.deviations_format = ParseDeviationsFormat(s);
                    }},
       {}, "", kAll, "per-point output: deviations.csv, deviations.ply (binary PLY), both, or auto "
       "(the PLY above 200000 points, else the CSV)"},
      {"max_memory_mb", {}, "MB", "MB", Field(max_memory_mb), AtLeast(0), "",
       kCommandLine | kManifest,
       "refuse, before reading it, a point file whose check would need more memory than this "
       "(estimated from its point count; an error verdict, exit 2; 0: no limit)"},
      {"depth_stage", {}, "", "", Field(registration.depth_buffer_stage), {}, "", kCommandLine,
       "depth-buffer registration stage before the exact refinement"},
      {"depth_rendering", {}, "", "R",
       OptionChoice{{"software", "egl"},
                    [](const CheckOptions& o) { return std::string(ToString(o.depth_rendering)); },
                    [](CheckOptions& o, const std::string& s) {
                      o.depth_rendering = ParseDepthRendering(s);
                    }},
       {}, "", kCommandLine, "who draws the depth-buffer stage's design images: the CPU rasteriser "
       "(software) or the EGL renderer (a GPU, else Mesa's llvmpipe)"},
  };
}

// Rows: registration (JSON in and out only).
std::vector<OptionSpec> RegistrationRows() {
  using registration::ParseOptimiserAlgorithm;
  using registration::ParseRobustKernel;
  return {
      {"guess_coarse_angle_steps", {}, "", "N",
       Field(registration.initial_guess.coarse_angle_steps), AtLeast(1), "", 0, "rotations about the optical axis in the coarse scan (over 360 deg)"},
      {"guess_fine_angle_range_deg", {}, "deg", "A",
       Field(registration.initial_guess.fine_angle_range_deg), AtLeast(0), "", 0,
       "the fine scan covers +- this around the best coarse angle"},
      {"guess_fine_angle_step_deg", {}, "deg", "A",
       Field(registration.initial_guess.fine_angle_step_deg), Above(0), "", 0, "fine scan step"},
      {"guess_subsample_points", {}, "", "N", Field(registration.initial_guess.subsample_points),
       AtLeast(10), "", 0, "points used for refining and judging the picked candidates"},
      {"guess_scan_points", {}, "", "N", Field(registration.initial_guess.scan_points),
       AtLeast(10), "", 0, "of those, points each scan candidate is scored on"},
      {"guess_refine_candidates", {}, "", "N", Field(registration.initial_guess.refine_candidates),
       AtLeast(1), "", 0, "distinct best candidates refined by Gauss-Newton"},
      {"guess_refine_iterations", {}, "", "N", Field(registration.initial_guess.refine_iterations),
       AtLeast(0), "", 0, "Gauss-Newton steps of the winning candidate, at most"},
      {"guess_race_iterations", {}, "", "N", Field(registration.initial_guess.race_iterations),
       AtLeast(1), "", 0, "steps every picked candidate takes before the cheapest goes on alone"},
      {"guess_min_candidate_separation_deg", {}, "deg", "A",
       Field(registration.initial_guess.min_candidate_separation_deg), AtLeast(0), "", 0,
       "refined candidates differ at least this much"},
      {"guess_symmetry_tolerance_um", {}, "um", "U",
       Field(registration.initial_guess.symmetry_tolerance_um), Above(0), "", 0,
       "coarse-scan cost range below this: rotationally symmetric"},
      {"guess_plane_sag_mm", {}, "mm", "S", Field(registration.initial_guess.plane_sag_mm),
       AtLeast(0), "", 0, "paraboloid sag over the aperture below this: try both sides"},
      {"guess_design_samples_per_axis", {}, "", "N",
       Field(registration.initial_guess.design_samples_per_axis), AtLeast(5), "", 0,
       "design sampled on this grid over its domain"},
      {"guess_threads", {}, "", "N", Field(registration.initial_guess.threads), AtLeast(0), "", 0,
       "foot-point threads of the guess (0: all cores)"},
      {"depth_chords_mm", {}, "mm", "C,...", Field(registration.depth_buffer.chords_mm), Above(0),
       "", 0, "design tessellation chord per depth-buffer level, coarse first"},
      {"depth_pixels", {}, "", "N,...", Field(registration.depth_buffer.pixels), Closed(8, 16384),
       "", 0, "viewport width (= height) per depth-buffer level"},
      {"depth_algorithm", {}, "", "A",
       OptionChoice{{"bobyqa", "praxis", "neldermead"},
                    [](const CheckOptions& o) {
                      return std::string(ToString(o.registration.depth_buffer.optimiser.algorithm));
                    },
                    [](CheckOptions& o, const std::string& s) {
                      o.registration.depth_buffer.optimiser.algorithm =
                          ParseOptimiserAlgorithm(s, "depth_algorithm");
                    }},
       {}, "", 0, "optimiser of the depth-buffer stage"},
      {"depth_initial_step_rotation_rad", {}, "rad", "R",
       Field(registration.depth_buffer.optimiser.initial_step_rotation_rad), Above(0), "", 0,
       "first probing step of each rotation"},
      {"depth_initial_step_translation_mm", {}, "mm", "T",
       Field(registration.depth_buffer.optimiser.initial_step_translation_mm), Above(0), "", 0,
       "first probing step of each translation"},
      {"depth_xtol_rotation_urad", {}, "urad", "R",
       Field(registration.depth_buffer.optimiser.xtol_rotation_urad), Above(0), "", 0,
       "stop when rotation steps fall below this"},
      {"depth_xtol_translation_um", {}, "um", "T",
       Field(registration.depth_buffer.optimiser.xtol_translation_um), Above(0), "", 0,
       "stop when translation steps fall below this"},
      {"depth_ftol_relative", {}, "", "F", Field(registration.depth_buffer.optimiser.ftol_relative),
       AtLeast(0), "", 0, "stop on this relative change of the cost (0: off)"},
      {"depth_max_evaluations", {}, "", "N",
       Field(registration.depth_buffer.optimiser.max_evaluations), AtLeast(1), "", 0,
       "most cost evaluations of a level"},
      {"depth_max_points", {}, "", "N", Field(registration.depth_buffer.max_points), AtLeast(0),
       "", 0, "more measured points are thinned to every k-th for this stage (0: all)"},
      {"depth_bound_rotation_rad", {}, "rad", "R",
       Field(registration.depth_buffer.optimiser.bound_rotation_rad), AtLeast(0), "", 0,
       "half-width of the searched rotation box (bobyqa: > the initial step)"},
      {"depth_bound_translation_mm", {}, "mm", "T",
       Field(registration.depth_buffer.optimiser.bound_translation_mm), AtLeast(0), "", 0,
       "half-width of the searched translation box (bobyqa: > the initial step)"},
      {"depth_level_step_factor", {}, "", "F", Field(registration.depth_buffer.level_step_factor),
       LeftOpen(0, 1), "", 0, "steps and box of a level = those of the previous one times this"},
      {"depth_coarse_xtol_factor", {}, "", "F",
       Field(registration.depth_buffer.coarse_xtol_factor), AtLeast(1), "", 0,
       "xtol of every level but the finest = the optimiser's times this"},
      {"depth_skip_coarse_levels", {}, "", "", Field(registration.depth_buffer.skip_coarse_levels),
       {}, "", 0,
       "skip a level whose chord is coarser than the initial guess's residual RMS (the finest "
       "level always runs)"},
      {"depth_min_overlap_fraction", {}, "", "F",
       Field(registration.depth_buffer.min_overlap_fraction), LeftOpen(0, 1), "", 0,
       "below this share of points on the surface the cost is penalised"},
      {"depth_trim_fraction", {}, "", "F", Field(registration.depth_buffer.trim_fraction),
       RightOpen(0, 0.5), "", 0, "share of the largest squared residuals left out"},
      {"depth_view_margin_mm", {}, "mm", "M", Field(registration.depth_buffer.view_margin_mm),
       Above(0), "", 0, "margin of the view around the design"},
      {"exact_max_points", {}, "", "N", Field(registration.exact_max_points), AtLeast(0), "", 0,
       "more points are thinned to every k-th for the registration's exact stage (0: all); the "
       "deviation rounds refit all"},
      {"exact_max_iterations", {}, "", "N", Field(registration.exact.max_iterations), AtLeast(0),
       "", 0, "Gauss-Newton steps that project every point, at most (each followed by up to 20 "
       "on the foot points' tangent planes)"},
      {"exact_translation_tolerance_um", {}, "um", "T",
       Field(registration.exact.translation_tolerance_um), Above(0), "", 0,
       "converged when a step moves less than this"},
      {"exact_rotation_tolerance_urad", {}, "urad", "R",
       Field(registration.exact.rotation_tolerance_urad), Above(0), "", 0,
       "... and turns less than this"},
      {"exact_robust_kernel", {}, "", "K",
       OptionChoice{{"huber", "tukey", "none"},
                    [](const CheckOptions& o) {
                      return std::string(ToString(o.registration.exact.robust_kernel));
                    },
                    [](CheckOptions& o, const std::string& s) {
                      o.registration.exact.robust_kernel =
                          ParseRobustKernel(s, "exact_robust_kernel");
                    }},
       {}, "", 0, "weighting of large residuals"},
      {"exact_huber_k_sigmas", {}, "", "K", Field(registration.exact.huber_k_sigmas), Above(0), "",
       0, "Huber threshold in robust scales"},
      {"exact_tukey_c_sigmas", {}, "", "C", Field(registration.exact.tukey_c_sigmas), Above(0), "",
       0, "Tukey cut-off in robust scales"},
      {"exact_min_robust_scale_um", {}, "um", "S", Field(registration.exact.min_robust_scale_um),
       Above(0), "", 0, "floor of the robust (MAD) scale"},
      {"exact_exclude_outside_face", {}, "", "", Field(registration.exact.exclude_outside_face), {},
       "", 0, "drop points whose foot point is outside the face's trim"},
      {"exact_undetermined_relative_eigenvalue", {}, "", "E",
       Field(registration.exact.undetermined_relative_eigenvalue), Open(0, 1), "", 0,
       "a pose direction below this share of the largest eigenvalue is undetermined"},
      {"exact_characteristic_length_mm", {}, "mm", "L",
       Field(registration.exact.characteristic_length_mm), AtLeast(0), "", 0,
       "length scaling rotations (0: RMS distance of the points from the origin)"},
      {"exact_max_step_rotation_rad", {}, "rad", "R",
       Field(registration.exact.max_step_rotation_rad), Above(0), "", 0, "a longer Gauss-Newton step is shortened to this rotation"},
      {"exact_max_step_translation_mm", {}, "mm", "T",
       Field(registration.exact.max_step_translation_mm), Above(0), "", 0,
       "... and to this translation"},
      {"exact_threads", {}, "", "N", Field(registration.exact.threads), AtLeast(0), "", 0,
       "foot-point threads of the refinement (0: all cores)"},
  };
}

// clang-format on

// The table, in help order.
std::vector<OptionSpec> MakeTable() {
  std::vector<OptionSpec> table;
  for (auto rows : {LensRows, RecordRows, ToleranceRows, AnalysisRows, RegistrationRows}) {
    std::vector<OptionSpec> part = rows();
    table.insert(table.end(), part.begin(), part.end());
  }
  return table;
}

#undef Field

std::string Kebab(std::string_view s) {
  std::string out(s);
  for (char& c : out)
    if (c == '_') c = '-';
  return out;
}

std::string Snake(std::string_view s) {
  std::string out(s);
  for (char& c : out)
    if (c == '-') c = '_';
  return out;
}

// Shortest text that reads back to the same double.
std::string NumberText(double v) {
  char buf[64];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return ec == std::errc() ? std::string(buf, end) : Str(v);
}

std::string UnitSuffix(const OptionSpec& s) {
  return s.unit.empty() ? std::string() : " " + std::string(s.unit);
}

bool InRange(double v, const OptionRange& r) {
  if (!std::isfinite(v)) return false;
  if (r.min_open ? !(v > r.min) : !(v >= r.min)) return false;
  if (r.max_open ? !(v < r.max) : !(v <= r.max)) return false;
  return true;
}

// `json`: the value came from a JSON file, whose rule says null where the command line's says
// 'off' (OptionJsonRule).
[[noreturn]] void OutOfRange(const OptionSpec& s,
                             const std::string& label,
                             const std::string& got,
                             bool json = false) {
  throw InvalidInputError(Str(label, " must be ", json ? OptionJsonRule(s) : OptionRule(s), ", got ", got));
}

void CheckNumber(const OptionSpec& s, double v, const std::string& label, bool json = false) {
  if (std::isnan(v) && !s.unset_word.empty()) return;
  if (!InRange(v, s.range)) OutOfRange(s, label, NumberText(v), json);
}

[[noreturn]] void NotA(const OptionSpec& s,
                       const std::string& label,
                       std::string_view text,
                       const char* what) {
  throw InvalidInputError(
      Str(label, ": '", Excerpt(text), "' is not ", what,
          s.unset_word.empty() ? "" : " or '" + std::string(s.unset_word) + "'"));
}

double DoubleFromText(const OptionSpec& s, std::string_view text, const std::string& label) {
  if (!s.unset_word.empty() && text == s.unset_word) return kNaN;
  const std::optional<double> v = ParseDecimal(text);
  if (!v) NotA(s, label, text, "a decimal number");
  CheckNumber(s, *v, label);
  return *v;
}

int IntFromText(const OptionSpec& s, std::string_view text, const std::string& label) {
  const std::optional<int> v = ParseDecimalInt(text);
  if (!v) NotA(s, label, text, "an integer");
  CheckNumber(s, *v, label);
  return *v;
}

// The one rule of free text (a station or operator name): valid UTF-8, no control character, at
// most spec.max_text_chars characters. Such a text goes into CSV, HTML and the history as it is.
void CheckText(const OptionSpec& s, std::string_view text, const std::string& label) {
  if (s.max_text_chars == 0) return;
  const std::string rule = Str(" (free text: at most ", s.max_text_chars,
                               " printable characters)");
  size_t chars = 0;
  for (size_t i = 0; i < text.size(); ++chars) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    const size_t n = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xe ? 3 : (c >> 3) == 0x1e ? 4 : 0;
    bool valid = n > 0 && i + n <= text.size();
    for (size_t k = 1; valid && k < n; ++k)
      valid = (static_cast<unsigned char>(text[i + k]) >> 6) == 0x2;
    if (!valid)
      throw InvalidInputError(Str(label, ": byte ", i + 1, " is not valid UTF-8", rule));
    unsigned code = n == 1 ? c : c & (0x7f >> n);
    for (size_t k = 1; k < n; ++k) code = (code << 6) | (static_cast<unsigned char>(text[i + k]) & 0x3f);
    if (code < 0x20 || (code >= 0x7f && code < 0xa0))
      throw InvalidInputError(Str(label, ": character ", chars + 1, " is a control character", rule));
    i += n;
  }
  if (chars > s.max_text_chars)
    throw InvalidInputError(Str(label, ": '", Excerpt(text), "' is ", chars, " characters long", rule));
}

std::vector<std::string_view> SplitList(std::string_view text) {
  std::vector<std::string_view> items;
  size_t start = 0;
  for (size_t i = 0; i <= text.size(); ++i)
    if (i == text.size() || text[i] == ',') {
      items.push_back(text.substr(start, i - start));
      start = i + 1;
    }
  return items;
}

double DoubleFromJson(const OptionSpec& s, const nlohmann::json& v, const std::string& label) {
  if (v.is_null() && !s.unset_word.empty()) return kNaN;
  if (!v.is_number())
    throw InvalidInputError(
        Str(label, " must be a number",
            s.unset_word.empty() ? "" : " or null (" + std::string(s.unset_word) + ")"));
  const double d = v.get<double>();
  CheckNumber(s, d, label, true);
  return d;
}

int IntFromJson(const OptionSpec& s, const nlohmann::json& v, const std::string& label) {
  if (!v.is_number_integer()) throw InvalidInputError(Str(label, " must be an integer"));
  const long long i = v.get<long long>();
  if (i < std::numeric_limits<int>::min() || i > std::numeric_limits<int>::max())
    OutOfRange(s, label, std::to_string(i), true);
  CheckNumber(s, static_cast<double>(i), label, true);
  return static_cast<int>(i);
}

std::string JoinNames(const std::vector<std::string_view>& names) {
  std::string out;
  for (size_t i = 0; i < names.size(); ++i)
    out += (i == 0 ? "" : i + 1 == names.size() ? " or " : ", ") + std::string(names[i]);
  return out;
}

void SetChoice(CheckOptions& o,
               const OptionSpec& s,
               const OptionChoice& c,
               const std::string& name,
               const std::string& label) {
  for (std::string_view n : c.names)
    if (n == name) {
      c.set(o, name);
      return;
    }
  throw InvalidInputError(Str(label, ": '", Excerpt(name), "' is not ", OptionRule(s)));
}

// A field is read through the same reference function that writes it; it does not modify.
CheckOptions& Mutable(const CheckOptions& o) { return const_cast<CheckOptions&>(o); }

}  // namespace

std::string OptionSpec::Flag() const {
  if (const auto* b = std::get_if<bool& (*)(CheckOptions&)>(&field)) {
    CheckOptions defaults;
    if ((*b)(defaults)) return "--no-" + Kebab(name);
  }
  return "--" + Kebab(name);
}

std::vector<std::string> OptionSpec::AliasFlags() const {
  std::vector<std::string> out;
  for (std::string_view a : aliases) out.push_back("--" + std::string(a));
  return out;
}

const std::vector<OptionSpec>& CheckOptionTable() {
  static const std::vector<OptionSpec> table = MakeTable();
  return table;
}

const OptionSpec* FindOption(std::string_view name) {
  const std::string snake = Snake(name);
  for (const OptionSpec& s : CheckOptionTable()) {
    if (s.name == snake || s.Flag() == "--" + Kebab(name)) return &s;
    for (std::string_view a : s.aliases)
      if (Snake(a) == snake) return &s;
  }
  return nullptr;
}

std::optional<double> ParseDecimal(std::string_view t) {
  auto digit = [&](size_t i) { return i < t.size() && t[i] >= '0' && t[i] <= '9'; };
  size_t i = 0, digits = 0;
  if (i < t.size() && (t[i] == '+' || t[i] == '-')) ++i;
  while (digit(i)) ++i, ++digits;
  if (i < t.size() && t[i] == '.') {
    ++i;
    while (digit(i)) ++i, ++digits;
  }
  if (digits == 0) return std::nullopt;
  if (i < t.size() && (t[i] == 'e' || t[i] == 'E')) {
    ++i;
    if (i < t.size() && (t[i] == '+' || t[i] == '-')) ++i;
    if (!digit(i)) return std::nullopt;
    while (digit(i)) ++i;
  }
  if (i != t.size()) return std::nullopt;
  std::string_view s = t;
  if (s.front() == '+') s.remove_prefix(1);  // from_chars takes no '+'
  double v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || end != s.data() + s.size() || !std::isfinite(v)) return std::nullopt;
  return v;
}

std::optional<int> ParseDecimalInt(std::string_view t) {
  std::string_view s = t;
  const bool negative = !s.empty() && s.front() == '-';
  if (!s.empty() && (s.front() == '+' || s.front() == '-')) s.remove_prefix(1);
  if (s.empty()) return std::nullopt;
  for (char c : s)
    if (c < '0' || c > '9') return std::nullopt;
  long long v = 0;
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || end != s.data() + s.size()) return std::nullopt;
  if (negative) v = -v;
  if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max())
    return std::nullopt;
  return static_cast<int>(v);
}

std::string OptionRule(const OptionSpec& s) {
  if (const auto* c = std::get_if<OptionChoice>(&s.field)) return "one of " + JoinNames(c->names);
  if (s.IsFlag()) return "true or false";
  if (std::holds_alternative<std::filesystem::path& (*)(CheckOptions&)>(s.field))
    return "a file path";
  if (std::holds_alternative<std::string& (*)(CheckOptions&)>(s.field))
    return s.max_text_chars ? Str("free text, at most ", s.max_text_chars, " printable characters")
                            : "text";
  const OptionRange& r = s.range;
  const bool lo = std::isfinite(r.min), hi = std::isfinite(r.max);
  std::string rule;
  if (lo && hi)
    rule = Str("in ", r.min_open ? "(" : "[", NumberText(r.min), ", ", NumberText(r.max),
               r.max_open ? ")" : "]", UnitSuffix(s));
  else if (lo)
    rule = Str(r.min_open ? "> " : ">= ", NumberText(r.min), UnitSuffix(s));
  else if (hi)
    rule = Str(r.max_open ? "< " : "<= ", NumberText(r.max), UnitSuffix(s));
  else
    rule = "a finite number";
  if (!s.unset_word.empty()) rule += " or '" + std::string(s.unset_word) + "'";
  return rule;
}

// In a JSON file the unset value is null; the command line's word ('off', 'auto') is refused there.
std::string OptionJsonRule(const OptionSpec& s) {
  std::string rule = OptionRule(s);
  if (s.unset_word.empty()) return rule;
  const std::string word = " or '" + std::string(s.unset_word) + "'";
  if (rule.size() >= word.size() && rule.compare(rule.size() - word.size(), word.size(), word) == 0)
    rule.replace(rule.size() - word.size(), word.size(),
                 " or null (" + std::string(s.unset_word) + ")");
  return rule;
}

void SetOptionFromText(CheckOptions& o,
                       const OptionSpec& s,
                       std::string_view text,
                       const std::string& label) {
  std::visit(
      [&](const auto& f) {
        using F = std::decay_t<decltype(f)>;
        if constexpr (std::is_same_v<F, OptionChoice>) {
          SetChoice(o, s, f, std::string(text), label);
        } else if constexpr (std::is_same_v<F, double& (*)(CheckOptions&)>) {
          f(o) = DoubleFromText(s, text, label);
        } else if constexpr (std::is_same_v<F, int& (*)(CheckOptions&)>) {
          f(o) = IntFromText(s, text, label);
        } else if constexpr (std::is_same_v<F, std::optional<int>& (*)(CheckOptions&)>) {
          if (!s.unset_word.empty() && text == s.unset_word)
            f(o).reset();
          else
            f(o) = IntFromText(s, text, label);
        } else if constexpr (std::is_same_v<F, bool& (*)(CheckOptions&)>) {
          if (text != "true" && text != "false")
            throw InvalidInputError(Str(label, ": '", Excerpt(text), "' is not true or false"));
          f(o) = text == "true";
        } else if constexpr (std::is_same_v<F, std::string& (*)(CheckOptions&)> ||
                             std::is_same_v<F, std::filesystem::path& (*)(CheckOptions&)>) {
          CheckText(s, text, label);
          f(o) = std::string(text);
        } else if constexpr (std::is_same_v<F, std::vector<double>& (*)(CheckOptions&)>) {
          if (!s.unset_word.empty() && text == s.unset_word) {  // an unset list is empty
            f(o).clear();
            return;
          }
          std::vector<double> values;
          for (std::string_view item : SplitList(text))
            values.push_back(DoubleFromText(s, item, label));
          f(o) = values;
        } else {
          std::vector<int> values;
          for (std::string_view item : SplitList(text))
            values.push_back(IntFromText(s, item, label));
          f(o) = values;
        }
      },
      s.field);
}

void SetOptionFromJson(CheckOptions& o,
                       const OptionSpec& s,
                       const nlohmann::json& v,
                       const std::string& label) {
  std::visit(
      [&](const auto& f) {
        using F = std::decay_t<decltype(f)>;
        if constexpr (std::is_same_v<F, OptionChoice>) {
          if (!v.is_string()) throw InvalidInputError(Str(label, " must be ", OptionJsonRule(s)));
          SetChoice(o, s, f, v.get<std::string>(), label);
        } else if constexpr (std::is_same_v<F, double& (*)(CheckOptions&)>) {
          f(o) = DoubleFromJson(s, v, label);
        } else if constexpr (std::is_same_v<F, int& (*)(CheckOptions&)>) {
          f(o) = IntFromJson(s, v, label);
        } else if constexpr (std::is_same_v<F, std::optional<int>& (*)(CheckOptions&)>) {
          if (v.is_null())
            f(o).reset();
          else
            f(o) = IntFromJson(s, v, label);
        } else if constexpr (std::is_same_v<F, bool& (*)(CheckOptions&)>) {
          if (!v.is_boolean()) throw InvalidInputError(Str(label, " must be true or false"));
          f(o) = v.get<bool>();
        } else if constexpr (std::is_same_v<F, std::string& (*)(CheckOptions&)> ||
                             std::is_same_v<F, std::filesystem::path& (*)(CheckOptions&)>) {
          if (!v.is_string()) throw InvalidInputError(Str(label, " must be a string"));
          CheckText(s, v.get<std::string>(), label);
          f(o) = v.get<std::string>();
        } else {
          if (v.is_null() && !s.unset_word.empty()) {  // an unset list is empty
            f(o).clear();
            return;
          }
          if (!v.is_array() || v.empty())
            throw InvalidInputError(Str(label, " must be a list of numbers, each ", OptionJsonRule(s)));
          using Item = typename std::decay_t<decltype(f(o))>::value_type;
          std::vector<Item> values;
          for (const nlohmann::json& item : v) {
            if constexpr (std::is_same_v<Item, double>)
              values.push_back(DoubleFromJson(s, item, label));
            else
              values.push_back(IntFromJson(s, item, label));
          }
          f(o) = values;
        }
      },
      s.field);
}

nlohmann::json OptionToJson(const CheckOptions& options, const OptionSpec& s) {
  CheckOptions& o = Mutable(options);
  return std::visit(
      [&](const auto& f) -> nlohmann::json {
        using F = std::decay_t<decltype(f)>;
        if constexpr (std::is_same_v<F, OptionChoice>) {
          return f.get(o);
        } else if constexpr (std::is_same_v<F, double& (*)(CheckOptions&)>) {
          return std::isfinite(f(o)) ? nlohmann::json(f(o)) : nlohmann::json();
        } else if constexpr (std::is_same_v<F, std::optional<int>& (*)(CheckOptions&)>) {
          return f(o) ? nlohmann::json(*f(o)) : nlohmann::json();
        } else if constexpr (std::is_same_v<F, std::filesystem::path& (*)(CheckOptions&)>) {
          return f(o).string();
        } else if constexpr (std::is_same_v<F, std::vector<double>& (*)(CheckOptions&)> ||
                             std::is_same_v<F, std::vector<int>& (*)(CheckOptions&)>) {
          return f(o).empty() && !s.unset_word.empty() ? nlohmann::json() : nlohmann::json(f(o));
        } else {
          return f(o);
        }
      },
      s.field);
}

std::string OptionToText(const CheckOptions& options, const OptionSpec& s) {
  CheckOptions& o = Mutable(options);
  return std::visit(
      [&](const auto& f) -> std::string {
        using F = std::decay_t<decltype(f)>;
        if constexpr (std::is_same_v<F, OptionChoice>) {
          return f.get(o);
        } else if constexpr (std::is_same_v<F, double& (*)(CheckOptions&)>) {
          return std::isnan(f(o)) ? std::string(s.unset_word) : NumberText(f(o));
        } else if constexpr (std::is_same_v<F, int& (*)(CheckOptions&)>) {
          return std::to_string(f(o));
        } else if constexpr (std::is_same_v<F, std::optional<int>& (*)(CheckOptions&)>) {
          return f(o) ? std::to_string(*f(o)) : std::string(s.unset_word);
        } else if constexpr (std::is_same_v<F, bool& (*)(CheckOptions&)>) {
          return f(o) ? "true" : "false";
        } else if constexpr (std::is_same_v<F, std::string& (*)(CheckOptions&)>) {
          return f(o);
        } else if constexpr (std::is_same_v<F, std::filesystem::path& (*)(CheckOptions&)>) {
          return f(o).string();
        } else {
          if (f(o).empty()) return std::string(s.unset_word);
          std::string out;
          for (const auto& v : f(o)) out += (out.empty() ? "" : ",") + NumberText(v);
          return out;
        }
      },
      s.field);
}

void ValidateOptionTable(const CheckOptions& options) {
  CheckOptions& o = Mutable(options);
  for (const OptionSpec& s : CheckOptionTable()) {
    const std::string label = (s.places & kCommandLine) ? s.Flag() : std::string(s.name);
    std::visit(
        [&](const auto& f) {
          using F = std::decay_t<decltype(f)>;
          if constexpr (std::is_same_v<F, double& (*)(CheckOptions&)> ||
                        std::is_same_v<F, int& (*)(CheckOptions&)>) {
            CheckNumber(s, static_cast<double>(f(o)), label);
          } else if constexpr (std::is_same_v<F, std::optional<int>& (*)(CheckOptions&)>) {
            if (f(o)) CheckNumber(s, *f(o), label);
          } else if constexpr (std::is_same_v<F, std::vector<double>& (*)(CheckOptions&)> ||
                               std::is_same_v<F, std::vector<int>& (*)(CheckOptions&)>) {
            if (f(o).empty() && s.unset_word.empty())
              throw InvalidInputError(Str(label, ": no values"));
            for (const auto& v : f(o)) CheckNumber(s, static_cast<double>(v), label);
          } else if constexpr (std::is_same_v<F, std::string& (*)(CheckOptions&)>) {
            CheckText(s, f(o), label);
          }
          // Choices, bools, paths and other text hold valid values by their type.
        },
        s.field);
  }
}

nlohmann::json CheckOptionsToJson(const CheckOptions& o) {
  nlohmann::json j = {{"design", o.design_path.string()},
                      {"measured", o.measured_path.string()},
                      {"lens_id", o.lens_id}};
  for (const OptionSpec& s : CheckOptionTable()) j[std::string(s.name)] = OptionToJson(o, s);
  return j;
}

CheckOptions CheckOptionsFromJson(const nlohmann::json& object,
                                  const CheckOptions& base,
                                  const std::string& source) {
  if (!object.is_object()) throw InvalidInputError(source + ": options must be a JSON object");
  CheckOptions o = base;
  for (const auto& [key, value] : object.items()) {
    const std::string label = source + ": " + Excerpt(key);
    if (key == "design" || key == "measured" || key == "lens_id") {
      if (!value.is_string()) throw InvalidInputError(label + " must be a string");
      const std::string text = value.get<std::string>();
      if (key == "design")
        o.design_path = text;
      else if (key == "measured")
        o.measured_path = text;
      else
        o.lens_id = text;
      continue;
    }
    const OptionSpec* s = FindOption(key);
    if (!s || s->name != key)
      throw InvalidInputError(Str(source, ": unknown option '", Excerpt(key), "'",
                                  s ? " (its name is '" + std::string(s->name) + "')" : ""));
    SetOptionFromJson(o, *s, value, label);
  }
  return o;
}

void ApplyToleranceFile(const std::filesystem::path& path, CheckOptions& options) {
  const nlohmann::json j = ReadJsonFile(path, input_kind::kTolerances);
  const std::string name = path.string();
  if (!j.is_object()) throw InvalidInputError(name + ": expected a JSON object");
  CheckOptions o = options;
  std::map<const OptionSpec*, std::string> seen;  // an option named twice (by an alias) is an error
  for (const auto& [key, value] : j.items()) {
    const OptionSpec* s = FindOption(key);
    if (!s || !(s->places & kToleranceFile)) {
      std::string known;
      for (const OptionSpec& t : CheckOptionTable())
        if (t.places & kToleranceFile) known += (known.empty() ? "" : ", ") + std::string(t.name);
      throw InvalidInputError(Str(name, ": unknown field '", Excerpt(key), "' (known: ", known, ")"));
    }
    if (const auto [it, fresh] = seen.emplace(s, key); !fresh)
      throw InvalidInputError(
          Str(name, ": '", Excerpt(key), "' and '", Excerpt(it->second), "' both set ", s->name));
    SetOptionFromJson(o, *s, value, name + ": " + Excerpt(key));
  }
  options = o;
}

CheckOptions ReadOptionsFile(const std::filesystem::path& path, const CheckOptions& base) {
  const nlohmann::json j = ReadJsonFile(path, input_kind::kOptions);
  if (j.is_object() && j.contains("options") && j.contains("verdict"))
    return CheckOptionsFromJson(j["options"], base, path.string() + ": options");
  return CheckOptionsFromJson(j, base, path.string());
}

}  // namespace lensqc::qc
