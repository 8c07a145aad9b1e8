// The pose parametrisation of the depth-buffer registration paper (Labsik, Sturm, Greiner): a unit
// quaternion is stored as its three smallest-magnitude components, the fourth (the largest) is
// reconstructed with a fixed, non-negative sign. Used as an increment about a reference pose the
// dropped component is always w (close to 1), so the chart stays well conditioned for any pose.
//
// Parameter vector p (6 values, physical units):
//   p[0..2]  x, y, z of the increment quaternion (dimensionless, about half the rotation in rad)
//   p[3..5]  translation increment in mm
// The increment acts in the target frame of the reference (the design frame for
// design_from_measurement): pose = increment * reference, the rotation is about the target frame's
// origin (the design's apex), so rotation and translation are not coupled by a long lever arm.
#pragma once

#include <Eigen/Core>

#include "core/rigid3.h"

namespace lensqc::registration {

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

// Which component of a unit quaternion the chart reconstructs, in the order (w, x, y, z).
struct QuaternionChart {
  int dropped_index = 0;  // 0 = w, 1 = x, 2 = y, 3 = z
};

// The chart that drops the largest-magnitude component of `q` (the paper's choice).
QuaternionChart ChooseChart(const Eigen::Quaterniond& q);

// The three kept components of `q` (in (w, x, y, z) order, the dropped one skipped), after flipping
// the sign of q so that the dropped component is non-negative (q and -q are the same rotation).
Eigen::Vector3d ToChart(const Eigen::Quaterniond& q, const QuaternionChart& chart);

// The unit quaternion with the kept components `c` and the dropped one sqrt(1 - |c|^2) >= 0. Where
// |c| > 1 (outside the chart, an optimiser may probe there) c is scaled back onto the unit sphere
// and the dropped component is 0, so every input gives a valid rotation.
Eigen::Quaterniond FromChart(const Eigen::Vector3d& c, const QuaternionChart& chart);

// pose = increment(p) * reference, see the file comment. PoseFromParams(0, ref) == ref.
Rigid3d PoseFromParams(const Vec6& p, const Rigid3d& reference);

// The inverse of PoseFromParams: the p with PoseFromParams(p, reference) == pose (rotation up to
// the sign of the quaternion, which is fixed so that the increment's w >= 0).
Vec6 ParamsFromPose(const Rigid3d& pose, const Rigid3d& reference);

}  // namespace lensqc::registration
