// A correction surface for the generator: the design's sag minus the smoothed measured deviation,
// on a regular grid over the blank, as a DCS sag grid (core/sag_grid.h) for `--correction-out`.
//
// - Smoothing: the deviation's Zernike series (core/zernike.h, the fit of `lensqc check`, order 8
//   by default). It is the form the lab acts on: smooth, global, with the measurement noise and the
//   outliers left out, and it is what result.json reports. Its residual (detail finer than the
//   order resolves) is not corrected. Beyond the fit radius the series is an extrapolation that
//   grows like rho^order, so those nodes are unknown ('?'). So are the nodes inside the fit radius
//   that no measured point is near (MeasuredArea): the series there is fitted to nothing (half a
//   lens measured has the whole lens's fit radius).
// - Direction: the deviation d is along the design normal n; the grid is along z. The corrected
//   surface is the design moved by -d along n; over a node (x, y) its z is, to first order in d,
//     z_correction(x, y) = z_design(x, y) - d(x, y) / n_z(x, y)
//   (n_z = 0.94 at 20 degrees of slope: the normal deviation is 6 % smaller than the z step).
// - z_design(x, y) is the design surface point whose design-frame x, y are the node's, found by
//   Newton's method on S(u, v).xy from a foot-point seed (ExactSurface::Project).
#pragma once

#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/sag_grid.h"
#include "core/zernike.h"

namespace lensqc::qc {

struct CorrectionOptions {
  double grid_step_mm = 0.5;       // node spacing along x and y (0.05 .. 5)
  double blank_diameter_mm = 0.0;  // the grid is the square of this side centred on the design
                                   // origin (rounded down to whole steps); 0: the largest such
                                   // square inside the design's bounds
  std::string eye = "R";           // SURFMT eye, R or L
  std::string surface = "F";       // SURFMT surface letter (F front, B back)
  // Throws InvalidInputError naming the option (--correction-step, --blank-mm) as typed.
  void Validate() const;
};

// Where the deviation was measured: a node is measured when one of `points_mm` (the design x, y
// of the points the Zernike series was fitted to) lies within `radius_mm` of it, the rule by
// which the check counts a place as covered (radius: the point spacing).
struct MeasuredArea {
  std::vector<Vec2> points_mm;
  double radius_mm = 0;  // > 0
};

struct CorrectionGrid {
  SagGrid grid;                      // z of the corrected surface, mm, NaN where unknown
  size_t known_nodes = 0;            // nodes within the Zernike radius, measured and on the design
  size_t outside_radius_nodes = 0;   // '?' because beyond the measured (fitted) area
  size_t unmeasured_nodes = 0;       // '?' because inside the radius but no measured point near
  size_t off_design_nodes = 0;       // '?' because the design has no surface over the node
  double max_abs_correction_um = 0;  // largest |z_correction - z_design| over the known nodes
};

// The design z over (x, y): the surface point with those design x, y; false (and z untouched) if
// the design has none there (outside its face) or Newton's method does not converge. `seed`, if
// given, is the starting (u, v) and receives the solution.
bool DesignZAt(const ExactSurface& design,
               double x_mm,
               double y_mm,
               double* z_mm,
               Vec3* normal = nullptr,
               Vec2* seed = nullptr);

// Builds the grid. `deviation_um` is the Zernike fit of the deviation in µm (FitZernike);
// `measured`, if given, leaves the nodes it does not cover unknown. Throws InvalidInputError for
// invalid options, a fit without coefficients or radius, or a measured area without points or
// with a radius that is not positive.
CorrectionGrid MakeCorrectionGrid(const ExactSurface& design,
                                  const ZernikeFit& deviation_um,
                                  const CorrectionOptions& options = {},
                                  const MeasuredArea* measured = nullptr);

}  // namespace lensqc::qc
