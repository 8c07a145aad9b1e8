// The deviation of a measured lens surface from its exact design, point by point, and what the
// check derives from it: local outliers, the rounds of outliers and ideal fit, the coverage of
// the clear aperture, the deviation's statistics and form, and the measurement's local noise.
// Plain functions over plain structs; the least-squares fit itself is the caller's (a
// registration module above this one), handed in as a function.
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <memory>
#include <vector>

#include "core/exact_surface.h"
#include "core/geometry.h"
#include "core/rigid3.h"

namespace lensqc::metrology {

// ---- The field ------------------------------------------------------------------------------

struct DeviationOptions {
  double probe_radius_mm = 0;         // ball radius (0: the points are surface points)
  double aperture_diameter_mm = 0;    // statistics aperture about the design axis; 0: all points
  // The judged area as a closed polygon (design xy, mm; an edged lens's outline, issue 30):
  // when not empty it replaces the aperture disc.
  std::vector<Vec2> judged_outline_mm;
  double outlier_sigmas = 5;          // see LocalOutliers
  double outlier_floor_um = 1;        // see LocalOutliers
  int max_rounds = 4;                 // outlier / fit rounds until the outlier set settles
};

// The 8 nearest neighbours of each point on the design, as LocalOutliers found them.
// `sigmas`, or Chauvenet's criterion for `count` residuals where that is larger: the t beyond
// which noise alone (Gaussian) would put half a point, erfc(t / sqrt 2) = 0.5 / count (5.0 at
// 872 000 points, 5.45 at 10^7, 5.65 at 10^7.5): a scanner's ten million points would otherwise
// lose their own noise's extremes to the outliers (8 of 10 M at 5 sigma, the PV 3.15 against 3.28 um).
double OutlierSigmasFor(double sigmas, size_t count);

struct OutlierNeighbourhoods {
  std::vector<size_t> valid;  // the points with a finite deviation, in order
  // Of each, itself and its 8 nearest among `valid` (9 a row); shared, not copied, with the
  // reader's (PointSetReport::nearest) when that has rows of 9.
  std::shared_ptr<const std::vector<uint32_t>> table;
};

// The deviation of every point from the exact design at one pose.
struct DeviationField {
  Rigid3d design_from_measurement;        // the pose the field was computed at
  std::vector<Vec3> surface_design;       // probe-compensated points, design frame, mm
  std::vector<FootPoint> feet;            // foot points of the centres on the design
  std::vector<double> deviation_um;       // signed along the design normal; NaN off the design
  std::vector<uint8_t> is_outlier;        // LocalOutliers
  std::vector<uint8_t> in_aperture;       // within the statistics aperture
  int rounds = 0;                         // outlier / fit rounds run (RunDeviationRounds)
  // The last outlier pass's neighbourhoods (RunDeviationRounds; shared by copies), for LocalNoise
  // over the same points.
  std::shared_ptr<const OutlierNeighbourhoods> neighbourhoods;

  size_t size() const { return deviation_um.size(); }
  // On the design and not an outlier: what covers the aperture and what the power fits use.
  bool Good(size_t i) const;
  // Good and in the aperture: what the statistics use.
  bool Used(size_t i) const;
  // Fraction of all points whose foot point lies inside the design (converged, not on its edge).
  double OnDesignFraction() const;
};

// Gross outliers: points whose deviation differs from the median of their 8 nearest neighbours'
// by more than `sigmas` robust standard deviations (1.4826 MAD) of those local residuals
// (OutlierSigmasFor: more where the points are so many that noise alone would reach `sigmas`)
// and by more than `floor_um`. A smooth bump wider than the point spacing stays in. NaN deviations are
// never outliers (they are off the design).
//
// `neighbourhoods`, when given, keeps the neighbours found for a later call on the same points
// as a refit moved them (micrometres, far below their spacing): with the same points on the
// design it uses them again instead of searching anew (the deviation rounds' second pass).
// Neighbourhoods of every point (NeighbourhoodsOfAll: `valid` all of them) serve the points on
// the design whose 8 neighbours lie on it too; a point with a neighbour off the design (at the
// face's edge) has its 8 nearest on the design searched among `positions` alone, as a search
// among the points on the design would find them (up to exact ties).
std::vector<uint8_t> LocalOutliers(const std::vector<Vec3>& positions,
                                   const std::vector<double>& deviation_um, double sigmas,
                                   double floor_um,
                                   OutlierNeighbourhoods* neighbourhoods = nullptr);

// One pass at `design_from_measurement` (no outliers, aperture from options): each centre's foot
// point on the design, the touched point one ball radius below it along the design normal.
// `seeds_uv`, when given (one per centre: the (u, v) an earlier pass at a nearby pose found, NaN
// where it found none; SeedsOf), start each foot-point search there.
DeviationField DeviationAtPose(const ExactSurface& design, const std::vector<Vec3>& centres,
                               const Rigid3d& design_from_measurement,
                               const DeviationOptions& options,
                               const std::vector<Vec2>* seeds_uv = nullptr);

// Each foot point's (u, v), NaN for one that did not converge: a later pass's seeds.
std::vector<Vec2> SeedsOf(const std::vector<FootPoint>& feet);

// The ideal fit of the used points (surface points in the measurement frame) from `start`: the
// design_from_measurement that minimises their distances to the design. `seeds_uv`: each
// point's foot point (u, v) at `start`, to start its searches from.
using PoseFit = std::function<Rigid3d(const std::vector<Vec3>& used_measurement,
                                      const std::vector<Vec2>& seeds_uv, const Rigid3d& start)>;

// Deviation passes from `start`: outliers, then `fit` of the good points in the aperture,
// repeated until the outlier set settles (at most options.max_rounds fits). Throws
// InvalidInputError (naming `path`) when fewer than half the points lie on the design: the
// measurement does not belong to this design.
// `neighbourhoods`: where known, the centres' own (OutlierNeighbourhoods of them all, e.g. the
// reader's, PointSetReport::nearest; a rigid pose keeps the centres' distances, and the touched
// points lie a ball radius below them), else found among the points on the design.
DeviationField RunDeviationRounds(const ExactSurface& design, const std::vector<Vec3>& centres,
                                  const Rigid3d& start, const DeviationOptions& options,
                                  const PoseFit& fit, const std::string& path,
                                  OutlierNeighbourhoods neighbourhoods = {});

// The reader's neighbourhoods (rows of `row` >= 9, PointSetReport::nearest) as LocalOutliers
// keeps them: every point valid, each row's first 9. Empty when there are none.
OutlierNeighbourhoods NeighbourhoodsOfAll(
    const std::shared_ptr<const std::vector<uint32_t>>& rows, size_t row, size_t n);

// ---- Coverage of the clear aperture ---------------------------------------------------------

struct CoverageOptions {
  double aperture_mm = 0;         // clear aperture diameter about the design origin (> 0)
  double spacing_mm = 0;          // a place is covered within this distance of a point; 0: the
                                  // points' spacing (median distance to the 4th nearest neighbour)
  double min_fraction = 0.9;      // least covered fraction of the aperture's area for a verdict
};

// How much of the clear aperture the used points cover (a verdict needs min_fraction of it).
struct Coverage {
  double aperture_mm = 0;            // clear aperture diameter judged, about the design origin
  std::string aperture_source;       // where it came from ("--aperture-mm", "the design's face")
  double aperture_area_mm2 = 0;      // its area
  double covered_area_mm2 = 0;       // area within spacing_mm of a used point
  double fraction = 0;               // covered / aperture area
  double spacing_mm = 0;             // the distance that counts as covered: the point spacing
  double min_fraction = 0.9;         // what a verdict needs
  bool sufficient = false;           // fraction >= min_fraction
};

// The fraction of the aperture disk (about the design origin) within the spacing of a point,
// from a regular sampling of the disk (at least 200 samples across, finer than spacing / 2 up to
// 600). Points are xy in the design frame. Fewer than 5 points cover nothing.
Coverage ComputeCoverage(const std::vector<Vec2>& xy_mm, const CoverageOptions& options);

// The same for a closed polygon (an edged lens's outline, issue 30; vertices in order, either
// orientation, the last joined to the first): the fraction of its area within the spacing of a
// point, from the same sampling over its bounding box (at least 200 samples along its longer
// side, finer than spacing / 2 up to 600). options.aperture_mm is not used (the result's
// aperture_mm is 0); aperture_area_mm2 is the polygon's area. A polygon of fewer than 3
// vertices or points fewer than 5 cover nothing.
Coverage ComputeOutlineCoverage(const std::vector<Vec2>& xy_mm, const std::vector<Vec2>& outline_mm,
                                const CoverageOptions& options);

// The area of a simple polygon (shoelace; positive whatever the orientation).
double PolygonArea(const std::vector<Vec2>& polygon);

// Whether `p` lies inside a simple polygon (crossing number; a point on an edge may go either way).
bool InsidePolygon(const std::vector<Vec2>& polygon, const Vec2& p);

// ---- Statistics and form --------------------------------------------------------------------

inline constexpr double kNotComputed = std::numeric_limits<double>::quiet_NaN();

// Figures are NaN until computed: a lens that could not be checked reports none (null in JSON).
struct DeviationStats {
  size_t count = 0;  // points in the statistics (in aperture, not outliers)
  double rms_um = kNotComputed, pv_um = kNotComputed, mean_um = kNotComputed,
         std_um = kNotComputed, min_um = kNotComputed, max_um = kNotComputed,
         p95_abs_um = kNotComputed;
};

// Statistics of the used deviations (um). NaN figures for an empty set.
DeviationStats ComputeDeviationStats(const std::vector<double>& used_um);

// Form after removing piston, tilt and a best-fit sphere from the deviation (ISO 10110-5 style).
struct FormStats {
  double sagitta_error_um = kNotComputed;     // the fitted sphere term's sag at the aperture edge
  double irregularity_pv_um = kNotComputed;   // PV of what remains
  double irregularity_rms_um = kNotComputed;
  double aperture_radius_mm = kNotComputed;   // radius of the points used
};

// Piston, tilt and a sphere term (x^2 + y^2) fitted to the deviations by least squares.
FormStats ComputeForm(const std::vector<Vec3>& positions, const std::vector<double>& deviation_um);

// ---- Noise ----------------------------------------------------------------------------------

// Local noise (1 sigma) of values at positions: each value against the mean of its k nearest
// neighbours, robustly (1.4826 MAD), corrected for the neighbour mean's own noise. NaN with fewer
// than k + 1 values.
// `table`, when given, holds each point's k + 1 nearest (itself first) as rows of
// NeighborIndex::NearestTable, found earlier for these points; a kNoNeighbour entry is none.
constexpr uint32_t kNoNeighbour = UINT32_MAX;
double LocalNoise(const std::vector<Vec3>& positions, const std::vector<double>& values, int k,
                  const std::vector<uint32_t>* table = nullptr);

// LocalNoise (k = 8) of the points kept (keep[i] of every point i, values[i] of each) with the
// deviation rounds' neighbourhoods of `all` (9 a row), among the kept points only: the
// statistics' points (a million less the outliers and the rim) without a second search, nor a
// renumbered copy of the table. NaN when `all` has no table or does not hold every kept point.
double LocalNoiseAmong(const OutlierNeighbourhoods& all, const std::vector<double>& values,
                       const std::vector<uint8_t>& keep);

// RMS over the used points of a pose covariance's effect on the deviations (1 sigma, um);
// `pose_covariance` in the registration's units (rad, mm; rotation first).
double PoseUncertaintyUm(const DeviationField& field, const Eigen::Matrix<double, 6, 6>& pose_covariance);

// Expanded (k = 2) uncertainty of an RMS over `count` deviations with local noise sigma_um.
// The RMS is known far better than a PV: at the least-squares pose it is stationary under small
// pose changes (the registration uncertainty enters only to second order), its statistical
// spread is between sigma / sqrt(2 count) (pure noise) and sigma / sqrt(count) (a form error well
// above the noise), and noise biases it upwards by sqrt(RMS^2 + sigma^2) - RMS, which is added so
// that a fail is never the noise's. NaN when sigma or the RMS is unknown.
double RmsUncertaintyUm(double rms_um, double sigma_um, size_t count);

}  // namespace lensqc::metrology
