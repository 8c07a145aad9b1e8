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
#include "registration/exact_refinement.h"

namespace lensqc::qc {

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
};

// The design's clear aperture: the diameter of the largest circle about the design origin inside
// the chosen face's xy bounds (a round lens face: its diameter; a rectangular patch: its
// inscribed circle). 0 when the origin lies outside the bounds.
double DesignApertureMm(const nurbs::Design& design);

// Reads the measurement (the design comes from `prepared`), hashes it, collects the reader's
// warnings and resolves the clear aperture: options.aperture_mm when > 0, else the aperture the
// point file declares (`# aperture_mm=60`), else the design's (DesignApertureMm).
// Throws InvalidInputError for a measurement that cannot be checked: too few points, no area,
// or an extent that contradicts its unit by 10x or more against the design (naming --units).
CheckInputs ReadCheckInputs(const CheckOptions& options, const PreparedDesign& prepared);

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

// Gross outliers: points whose deviation differs from the median of their 8 nearest neighbours'
// by more than `sigmas` robust standard deviations (1.4826 MAD) of those local residuals and by
// more than `floor_um`. A smooth bump wider than the point spacing stays in. NaN deviations are
// never outliers (they are off the design).
std::vector<uint8_t> LocalOutliers(const std::vector<Vec3>& positions,
                                   const std::vector<double>& deviation_um, double sigmas,
                                   double floor_um);

struct DeviationOptions {
  double probe_radius_mm = 0;         // ball radius (0: the points are surface points)
  double aperture_diameter_mm = 0;    // statistics aperture about the design axis; 0: all points
  double outlier_sigmas = 5;          // see LocalOutliers
  double outlier_floor_um = 1;        // see LocalOutliers
  registration::ExactRefinementOptions fit;  // the ideal least-squares fit (no robust kernel)
  int max_rounds = 4;                 // outlier / fit rounds until the outlier set settles
};

// The deviation of every point from the exact design at one pose.
struct DeviationField {
  Rigid3d design_from_measurement;        // the pose the field was computed at
  std::vector<Vec3> surface_design;       // probe-compensated points, design frame, mm
  std::vector<FootPoint> feet;            // foot points of the centres on the design
  std::vector<double> deviation_um;       // signed along the design normal; NaN off the design
  std::vector<uint8_t> is_outlier;        // LocalOutliers
  std::vector<uint8_t> in_aperture;       // within the statistics aperture
  registration::ExactRefinementResult fit;  // the last least-squares fit of the good points
  int rounds = 0;                         // fit rounds run

  size_t size() const { return deviation_um.size(); }
  // On the design, in the aperture and not an outlier: what the statistics use.
  bool Used(size_t i) const;
  // Fraction of all points whose foot point lies inside the design (converged, not on its edge).
  double OnDesignFraction() const;
};

// One pass at `design_from_measurement` (no outliers, aperture from options).
DeviationField DeviationAtPose(const ExactSurface& design, const std::vector<Vec3>& centres,
                               const Rigid3d& design_from_measurement,
                               const DeviationOptions& options);

// Deviation passes from `start`: outliers, then the least-squares fit of the good points in the
// aperture, repeated until the outlier set settles (at most options.max_rounds fits). Throws
// InvalidInputError (naming `path`) when fewer than half the points lie on the design after
// registration: the measurement does not belong to this design.
DeviationField RunDeviationRounds(const ExactSurface& design, const std::vector<Vec3>& centres,
                                  const Rigid3d& start, const DeviationOptions& options,
                                  const std::string& path);

// ---- 5. Coverage and plausibility ------------------------------------------------------------

struct CoverageOptions {
  double aperture_mm = 0;         // clear aperture diameter about the design origin (> 0)
  double spacing_mm = 0;          // a place is covered within this distance of a point; 0: the
                                  // points' spacing (median distance to the 4th nearest neighbour)
  double min_fraction = 0.9;      // least covered fraction of the aperture's area for a verdict
};

// The fraction of the aperture disk (about the design origin) within the spacing of a point,
// from a regular sampling of the disk (at least 200 samples across, finer than spacing / 2 up to
// 600). Points are xy in the design frame. Fewer than 5 points cover nothing.
Coverage ComputeCoverage(const std::vector<Vec2>& xy_mm, const CoverageOptions& options);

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

// Statistics of the used deviations (um). NaN figures for an empty set.
DeviationStats ComputeDeviationStats(const std::vector<double>& used_um);

// Piston, tilt and a sphere term (x^2 + y^2) fitted to the deviations by least squares.
FormStats ComputeForm(const std::vector<Vec3>& positions, const std::vector<double>& deviation_um);

// The form in the lab's language (issue 15): the deviations' Zernike fit (ANSI Z80.28 / OSA j,
// orthonormal on the unit disk of `radius_mm`) and the ISO 10110-5 figures. A point set that
// cannot determine them (too few points, not spread over the disk) leaves them unset with the
// reason in `note`: that is a missing figure, not a failed check.
struct FormLanguage {
  std::optional<ZernikeFit> zernike;
  std::optional<Iso10110Figures> iso10110;
  std::string note;
};
FormLanguage ComputeFormLanguage(const std::vector<Vec3>& positions,
                                 const std::vector<double>& deviation_um, double radius_mm,
                                 int zernike_order);

// ---- 7. Surface power ------------------------------------------------------------------------

// Power sites: at most one per `cell_mm` square (the point nearest its centre), in index order;
// site_of[i] is the position in `sites` of point i's cell's site.
struct PowerSites {
  std::vector<uint32_t> sites;
  std::vector<uint32_t> site_of;
};
PowerSites BinPowerSites(const std::vector<Vec3>& points, double cell_mm);

struct PowerOptions {
  double refractive_index = 1.5;
  int jet_k = 25;                 // least neighbours of a fit
  double radius_mm = 2.5;         // the operator's radius
  double site_mm = 0.5;           // power site cell
  double zone_fraction = 0.9;     // statistics over sites within this fraction of the used radius
};

// Per-point surface power (NaN where not computed) and the sites of the statistics.
struct PowerField {
  std::vector<double> design_mean_sphere_dpt, design_cylinder_dpt;      // analytic, design
  // The design as the measurement's jet operator sees it (fitted to the design surface under the
  // same points): what the deviations subtract.
  std::vector<double> design_fitted_mean_sphere_dpt, design_fitted_cylinder_dpt;
  std::vector<double> measured_mean_sphere_dpt, measured_cylinder_dpt;  // jet fit, measured
  std::vector<double> mean_sphere_deviation_dpt;  // measured - design, same jet operator
  std::vector<double> cylinder_deviation_dpt;     // power-vector difference as a cylinder >= 0
  std::vector<double> j0_deviation_dpt, j45_deviation_dpt;  // power-vector components of it
  std::vector<uint8_t> in_power_zone;             // a site used by the statistics
  size_t sites = 0;                               // jet fits made
  PowerStats stats;
  std::vector<Vec3> zone_positions;               // the statistics' sites (design frame)
  std::vector<double> zone_mean_sphere_dpt;       // their mean-sphere deviations
};
PowerField ComputePowerDeviation(const ExactSurface& design, const DeviationField& field,
                                 const PowerOptions& options);

// The power statistics a lens with no power error at all would show at this measurement's
// noise: the same points' design foot points moved along their normals by Gaussian noise of
// `noise_um` (a fixed seed: a check repeats exactly), through the same power operator. What the
// noise alone gives a P95 is no error of the lens (issue 33.2).
PowerStats NoiseOnlyPowerStats(const ExactSurface& design, const DeviationField& field,
                               const PowerOptions& options, double noise_um);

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

// ---- 8. Uncertainty --------------------------------------------------------------------------

// Local noise (1 sigma) of values at positions: each value against the mean of its k nearest
// neighbours, robustly (1.4826 MAD), corrected for the neighbour mean's own noise. NaN with fewer
// than k + 1 values.
double LocalNoise(const std::vector<Vec3>& positions, const std::vector<double>& values, int k);

// RMS over the used points of the pose covariance's effect on the deviations (1 sigma, um).
double RegistrationUncertaintyUm(const DeviationField& field);

// Expanded (k = 2) uncertainty of an RMS over `count` deviations with local noise sigma_um.
// The RMS is known far better than a PV: at the least-squares pose it is stationary under small
// pose changes (the registration uncertainty enters only to second order), its statistical
// spread is between sigma / sqrt(2 count) (pure noise) and sigma / sqrt(count) (a form error well
// above the noise), and noise biases it upwards by sqrt(RMS^2 + sigma^2) - RMS, which is added so
// that a fail is never the noise's. NaN when sigma or the RMS is unknown.
double RmsUncertaintyUm(double rms_um, double sigma_um, size_t count);

// ---- 9. Verdict ------------------------------------------------------------------------------

// The least counts a criterion needs (a verdict over fewer is indeterminate).
inline constexpr size_t kMinFormPoints = 20;  // PV and RMS: points used
inline constexpr size_t kMinPowerSites = 20;  // power P95 criteria: sites in the power zone

// The criteria of the tolerances that are set, each judged with its guard band and least count.
// A power P95 criterion the noise alone could bring to its limit (r.noise_power: the noise-only
// P95 at or above limit - U) does not pass and cannot fail on the noise: it is indeterminate with
// "too noisy to judge power", unless the part beyond the noise, sqrt(P95^2 - noise P95^2),
// alone exceeds limit + U.
std::vector<Criterion> JudgeTolerances(const Tolerances& tolerances, const CheckResult& r);

// What keeps a lens from a verdict whatever its criteria say, in words ("covers 12 % of the
// aperture", "registration did not converge: ...", "no criterion enabled"). Empty: none.
std::vector<std::string> VerdictGates(const CheckResult& r, const Plausibility& plausibility);

// The verdict and its reason from the criteria and the gates: a gate makes the lens
// indeterminate; otherwise fail if any criterion fails, else indeterminate if any is, else pass.
void DecideVerdict(const std::vector<std::string>& gates, CheckResult& r);

}  // namespace lensqc::qc
