// Surface power of the measured surface against the design's, point by point, by one jet
// operator on both (so the operator's own smoothing cancels), and its statistics over the inner
// aperture: what the check's power criteria judge.
#pragma once

#include <cstdint>
#include <vector>

#include "core/exact_surface.h"
#include "metrology/deviation_field.h"

namespace lensqc::metrology {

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

// One power quantity's deviation over the statistics' sites (D); NaN when there are none.
struct PowerSummary {
  double max_abs_dpt = kNotComputed, rms_dpt = kNotComputed, mean_dpt = kNotComputed;
  // 95th percentile of |deviation|: what the power criteria judge (the maximum of a noisy field
  // over thousands of points measures the noise's tail more than the lens).
  double p95_abs_dpt = kNotComputed;
};

struct PowerStats {
  size_t count = 0;          // power sites in the inner aperture used
  PowerSummary mean_sphere;  // measured - design mean sphere
  PowerSummary cylinder;     // the power-vector difference as a cylinder (>= 0)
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

// The power of the good points of `field` (on the design, not outliers, in or out of the
// aperture), fitted once per site and carried to the points of its cell; the statistics over the
// sites within options.zone_fraction of the aperture's used radius.
PowerField ComputePowerDeviation(const ExactSurface& design, const DeviationField& field,
                                 const PowerOptions& options);

// The power statistics a lens with no power error at all would show at this measurement's
// noise: the same points' design foot points moved along their normals by Gaussian noise of
// `noise_um` (a fixed seed: a check repeats exactly), through the same power operator. What the
// noise alone gives a P95 is no error of the lens (issue 33.2).
PowerStats NoiseOnlyPowerStats(const ExactSurface& design, const DeviationField& field,
                               const PowerOptions& options, double noise_um);

}  // namespace lensqc::metrology
