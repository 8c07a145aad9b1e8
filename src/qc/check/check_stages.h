// The stages of a check, each a plain function over plain structs. RunCheck (check.cc) is their
// list:
//   inputs -> probe compensation -> registration -> deviation rounds -> coverage and plausibility
//   -> statistics -> form -> power -> uncertainty -> verdict.
// Each stage is tested alone with a known answer (tests/qc/check_stages_test.cc). Nothing here
// writes files or logs a verdict; stages throw InvalidInputError only for input that cannot be
// checked at all, and report expected outcomes (too little coverage, an implausible fit) as values.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/point_set.h"
#include "core/rigid3.h"
#include "metrology/point_file_settings.h"
#include "metrology/point_set_io.h"
#include "nurbs/design.h"
#include "qc/check/check.h"
#include "qc/lens/placement.h"
#include "qc/lens/reference_points.h"
#include "metrology/deviation_field.h"
#include "metrology/power_deviation.h"
#include "registration/exact_refinement.h"

namespace lensqc::qc {

// The metrology stages the check runs (metrology/deviation_field.h, metrology/power_deviation.h).
using metrology::BinPowerSites;
using metrology::ComputeCoverage;
using metrology::ComputeDeviationStats;
using metrology::ComputeForm;
using metrology::ComputePowerDeviation;
using metrology::CoverageOptions;
using metrology::DeviationAtPose;
using metrology::LocalNoise;
using metrology::LocalOutliers;
using metrology::NoiseOnlyPowerStats;
using metrology::PoseUncertaintyUm;
using metrology::PowerOptions;
using metrology::PowerSites;
using metrology::RmsUncertaintyUm;

// ---- 1. Inputs -------------------------------------------------------------------------------

// The design and the measured ball centres, read and hashed.
struct CheckInputs {
  std::shared_ptr<const nurbs::Design> design;  // shared with a batch, or read here
  std::string design_sha256;
  PointSet centres;                      // ball centres as read, measurement (machine) frame, mm
  metrology::PointSetReport read_report;  // duplicates, far points, spacing
  std::string measurement_sha256;
  std::vector<std::string> warnings;     // for the result: duplicates, far points, reader's
  metrology::PointFileSettings settings;  // what the point file declares in its comments
  std::string source_name;                // the point file's name, for messages ("measured.xyz")
  std::optional<ReferencePoints> reference_points;  // options.reference_points_path, read
  std::optional<Rigid3d> design_from_machine;       // options.fixture_path, read
  registration::HeldDofs hold;                      // options.hold, parsed (needs the fixture)
  // The prism reference point (design frame, mm): the reference-point file's PRP when it has
  // one (a different --prp-mm is refused), else --prp-mm.
  Vec2 prp_mm = Vec2::Zero();
  double aperture_mm = 0;                // the clear aperture the statistics and coverage use
  std::string aperture_source;           // where aperture_mm came from, in words
  // The edged lens's outline (design frame, mm; issue 30's job stage): the judged area instead
  // of the aperture disc when not empty.
  std::vector<Vec2> judged_outline_mm;
};

// What the inputs stage reads and how: the check options' inputs (InputOptionsFor).
struct InputOptions {
  std::filesystem::path design_path;    // the design, named in messages
  std::filesystem::path measured_path;  // the point file
  metrology::LengthUnit units = metrology::LengthUnit::kMillimetre;  // of the point file
  size_t min_points = 26;               // least points of a check (a curvature fit's k + 1)
  double aperture_mm = 0;               // clear aperture; 0: the file's comment, else the design's
  std::filesystem::path reference_points_path;  // empty: none
  std::filesystem::path fixture_path;           // empty: none
  std::string hold;                     // components held at the fixture's values ("rz,tz")
  std::vector<double> prp_mm = {0.0, 0.0};  // the prism reference point option, [x, y]
};
InputOptions InputOptionsFor(const CheckOptions& options);

// The design's clear aperture: the diameter of the largest circle about the design origin inside
// the chosen face's xy bounds (a round lens face: its diameter; a rectangular patch: its
// inscribed circle). 0 when the origin lies outside the bounds.
double DesignApertureMm(const nurbs::Design& design);

// The measured ball centres as read and hashed, before anything of the design is known (so
// that a check reads them while it reads the design).
struct MeasuredPoints {
  PointSet centres;                       // as read, measurement (machine) frame, mm
  metrology::PointSetReport read_report;  // duplicates, far points, spacing
  std::string sha256;                     // of the file's bytes
};
// Throws what metrology::ReadPointSet throws (IoError, InvalidInputError naming file and line).
MeasuredPoints ReadMeasuredPoints(const InputOptions& options);

// The inputs of a check from the read measurement (the design comes from `prepared`): the
// reader's warnings collected and the clear aperture resolved: options.aperture_mm when > 0,
// else the aperture the point file declares (`# aperture_mm=60`), else the design's
// (DesignApertureMm). Throws InvalidInputError for a measurement that cannot be checked: too
// few points, no area, or an extent that contradicts its unit by 10x or more against the design
// (naming --units).
CheckInputs ReadCheckInputs(const InputOptions& options, const PreparedDesign& prepared,
                            MeasuredPoints measured);
// The same, reading the measurement first.
CheckInputs ReadCheckInputs(const InputOptions& options, const PreparedDesign& prepared);

// The lens id a check gives a measurement when none is set: the file's stem, unless that is a
// generic name a machine writes for every lens ("measured", "scan", "points", ...: see the .cc),
// then the name of the folder it is in ("job42/measured.xyz" -> "job42").
std::string DefaultLensId(const std::filesystem::path& measured_path);

// The options a check runs with: `given` with an auto (NaN) probe radius and refractive index
// taken from the point file's comments (`# probe_radius_mm=1 refractive_index=1.53`), else their
// defaults, by metrology::ResolvePointFileValues (the rule of every command). A value given as
// an option always wins. The sources are in words for the log and result.json.
struct ResolvedOptions {
  CheckOptions options;
  std::string probe_radius_source;      // "the option", "<file>'s probe_radius_mm comment", ...
  std::string refractive_index_source;
};
// `file_name` names the point file in the sources ("measured.xyz").
ResolvedOptions ResolvePointFileOptions(const CheckOptions& given,
                                        const metrology::PointFileSettings& settings,
                                        const std::string& file_name);

// ---- 2. Probe compensation before registration -----------------------------------------------

// The touched surface points estimated from the centres with the centres' own jet normals (the
// offset surface shares the surface's normals), towards -normal by the ball radius. A zero radius
// returns the centres. For the registration only, which uses no more than `max_points` of them
// (LensRegistrationOptions::exact_max_points): a larger set is thinned to every k-th centre first
// (0 keeps all).
PointSet CompensateWithJetNormals(const PointSet& centres,
                                  double probe_radius_mm,
                                  int jet_k,
                                  size_t max_points);

// ---- 3. Registration against a fixture ------------------------------------------------------

// True when most of the measured points (a subsample of at most 400), carried into the design
// frame by the fixture (design_from_machine), lie over the design's face and within 2 mm of it:
// then the registration starts from the fixture's pose.
bool FixtureOverlapsDesign(const ExactSurface& design, const std::vector<Vec3>& points,
                           const Rigid3d& design_from_machine);

// Of the two poses a half-turn-symmetric design cannot tell apart (D and Rz(pi) D, a toric's),
// the one whose placement against the fixture turns least about z: the made lens's pose.
Rigid3d NearestToFixture(const Rigid3d& design_from_measurement,
                         const Rigid3d& design_from_machine);

// ---- 4. Deviation rounds ---------------------------------------------------------------------

// RunDeviationRounds with the check's ideal fit (the exact refinement without a robust kernel,
// its held components): the deviation field at the fitted pose, and the last fit (its pose
// covariance, convergence and residuals: the registration's last word).
struct FittedDeviation {
  metrology::DeviationField field;
  registration::ExactRefinementResult fit;
};
FittedDeviation FitDeviation(const ExactSurface& design, const std::vector<Vec3>& centres,
                             const Rigid3d& start, const metrology::DeviationOptions& options,
                             const registration::ExactRefinementOptions& fit_options,
                             const std::string& path,
                             metrology::OutlierNeighbourhoods centres_neighbourhoods = {});

// ---- 5. Coverage and plausibility ------------------------------------------------------------

inline constexpr double kMinOnDesignFraction = 0.95;
// `check_origin` false (a fixture places the lens): only the on-design rule applies; where the
// lens sat is then the placement's criteria's to judge.
Plausibility CheckPlausibility(const DeviationField& field, double aperture_mm,
                               bool check_origin = true);

// The radius within which a check tests the design's symmetries (qc/lens/design_symmetry.h): 0.4 of
// the clear aperture, so that face samples moved by a symmetry test's 2 mm stay on the face.
double SymmetryRadiusMm(const CheckInputs& in);

// The placement options of the check's options (issue 13): index and limits, the PRP the inputs
// resolved (CheckInputs::prp_mm) and the symmetry radius (SymmetryRadiusMm).
PlacementOptions PlacementOptionsFor(const CheckOptions& options, const CheckInputs& in);

// The fitted pose in machine terms: where the design apex sits in the machine's xy, the design
// axis's tilt against machine z, and the twist about it (swing-twist decomposition).
LensPlacement MachinePlacement(const Rigid3d& design_from_measurement);

// ---- 6. Statistics and form ------------------------------------------------------------------

// The good points (on the design, not outliers) outside the statistics aperture: their count and
// largest |deviation|, the PV over every good point, and a warning when that PV exceeds
// `pv_limit_um` (NaN: no PV limit, no warning) -- an aperture smaller than the lens must not
// hide what the rest of the measurement shows.
OutsideJudgedArea OutsideJudgedAreaOf(const DeviationField& field, double pv_limit_um,
                                      double aperture_mm, const std::string& aperture_source);

// The form in the lab's language (issue 15): the deviations' Zernike fit (ANSI Z80.28 / OSA j,
// orthonormal on the unit disk of `radius_mm`) and the ISO 10110-5 figures (FormLanguage).
FormLanguage ComputeFormLanguage(const std::vector<Vec3>& positions,
                                 const std::vector<double>& deviation_um, double radius_mm,
                                 int zernike_order);

// ---- 7. Surface power ------------------------------------------------------------------------

// Power at the reference points and in the zones around DRP and NRP (issue 14), with the
// standard's criteria: the reference-point operator (qc/lens/reference_points.h) over the good points
// of `field` (on the design, not outliers), at the points and on a 1 mm grid over the zones. With
// a fixture, `field` is the deviation at the fixture's pose (DeviationAtPose), so that the
// reference points are where the fixture puts them on the made lens, and a turn or a shift shows
// as the power error it makes there. For a progressive lens (and `corridor` given) also the
// corridor profile over |y| <= `half_span_mm`.
ReferencePowerResult ComputeReferencePower(const ReferencePoints& points,
                                           const ExactSurface& design, const DeviationField& field,
                                           double refractive_index,
                                           const ReferencePowerOptions& options,
                                           std::optional<reports::CorridorProfile>* corridor = nullptr,
                                           double half_span_mm = 0);

// ---- 9. Verdict ------------------------------------------------------------------------------

// The least counts a criterion needs (a verdict over fewer is indeterminate).
inline constexpr size_t kMinFormPoints = 20;  // PV and RMS: points used
inline constexpr size_t kMinPowerSites = 20;  // power P95 criteria: sites in the power zone

// The criteria of the tolerances that are set, each judged with its guard band and least count.
// A power P95 criterion the noise alone could bring to its limit (u.noise_power: the noise-only
// P95 at or above limit - U) does not pass and cannot fail on the noise: it is indeterminate with
// "too noisy to judge power", unless the part beyond the noise, sqrt(P95^2 - noise P95^2),
// alone exceeds limit + U.
std::vector<Criterion> JudgeTolerances(const Tolerances& tolerances,
                                       const DeviationStats& deviation, const PowerStats& power,
                                       const UncertaintyBudget& u);

// What keeps a lens from a verdict whatever its criteria say, in words ("covers 12 % of the
// aperture", "registration did not converge: ...", "no criterion enabled"). Empty: none.
std::vector<std::string> VerdictGates(const CheckResult& r, const Plausibility& plausibility);

// The verdict and its reason from the criteria and the gates: a gate makes the lens
// indeterminate; otherwise fail if any criterion fails, else indeterminate if any is, else pass.
void DecideVerdict(const std::vector<std::string>& gates, CheckResult& r);

}  // namespace lensqc::qc
