// Helpers of the registration tests: known misplacements and the distance-change measure of
// registration error.
#pragma once

#include <algorithm>
#include <cmath>
#include <vector>

#include "common/analytic_surfaces.h"
#include "core/exact_surface.h"
#include "core/rigid3.h"

namespace lensqc::testing {

// The largest change, over the measured points, of their signed distance to the design between two
// registrations (um): the error measure that ignores undetermined (symmetric) directions.
inline double MaxDistanceChangeUm(const ExactSurface& design,
                                  const std::vector<Vec3>& points,
                                  const Rigid3d& a,
                                  const Rigid3d& b) {
  double worst = 0;
  for (const Vec3& p : points) {
    const FootPoint fa = design.Project(a * p);
    const FootPoint fb = design.Project(b * p);
    worst = std::max(worst, std::abs(fa.signed_distance_mm - fb.signed_distance_mm) * 1e3);
  }
  return worst;
}

// measurement_from_design: a rotation of `angle_deg` about an oblique axis and a shift of
// `shift_mm` in an oblique direction.
inline Rigid3d Misplacement(double angle_deg,
                            double shift_mm,
                            const Vec3& axis = Vec3(0.3, -0.8, 0.5),
                            const Vec3& direction = Vec3(0.6, 0.7, -0.4)) {
  return Rigid3d::FromAxisAngle(axis, angle_deg * M_PI / 180.0, shift_mm * direction.normalized());
}

// The pose error of `estimate` against `truth` as (omega rad, t mm) of the increment
// estimate = (exp(omega), t) * truth, i.e. rotations about the design origin, the convention of
// ExactRefinementResult::covariance.
inline Eigen::Matrix<double, 6, 1> PoseIncrement(const Rigid3d& estimate, const Rigid3d& truth) {
  const Rigid3d d = estimate * truth.Inverse();
  const Eigen::AngleAxisd aa(d.rotation);
  Eigen::Matrix<double, 6, 1> v;
  v.head<3>() = aa.angle() * aa.axis();
  v.tail<3>() = d.translation;
  return v;
}

// Largest |error| / standard uncertainty over the determined DOFs (uncertainty in urad / um).
inline double MaxErrorInSigmas(const Rigid3d& estimate,
                               const Rigid3d& truth,
                               const Eigen::Matrix<double, 6, 1>& uncertainty_urad_um) {
  const Eigen::Matrix<double, 6, 1> e = PoseIncrement(estimate, truth);
  double worst = 0;
  for (int i = 0; i < 6; ++i)
    if (std::isfinite(uncertainty_urad_um[i]))
      worst = std::max(worst, std::abs(e[i]) * (i < 3 ? 1e6 : 1e3) / uncertainty_urad_um[i]);
  return worst;
}

}  // namespace lensqc::testing
