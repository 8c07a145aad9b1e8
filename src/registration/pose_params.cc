#include "registration/pose_params.h"

#include <cmath>

namespace lensqc::registration {
namespace {

Eigen::Vector4d Wxyz(const Eigen::Quaterniond& q) { return {q.w(), q.x(), q.y(), q.z()}; }

}  // namespace

QuaternionChart ChooseChart(const Eigen::Quaterniond& q) {
  QuaternionChart chart;
  Wxyz(q.normalized()).cwiseAbs().maxCoeff(&chart.dropped_index);
  return chart;
}

Eigen::Vector3d ToChart(const Eigen::Quaterniond& q, const QuaternionChart& chart) {
  Eigen::Vector4d c = Wxyz(q.normalized());
  if (c[chart.dropped_index] < 0) c = -c;
  Eigen::Vector3d kept;
  for (int i = 0, k = 0; i < 4; ++i)
    if (i != chart.dropped_index) kept[k++] = c[i];
  return kept;
}

Eigen::Quaterniond FromChart(const Eigen::Vector3d& c, const QuaternionChart& chart) {
  Eigen::Vector3d kept = c;
  const double n2 = kept.squaredNorm();
  double dropped = 0.0;
  if (n2 > 1.0)
    kept /= std::sqrt(n2);
  else
    dropped = std::sqrt(1.0 - n2);
  Eigen::Vector4d wxyz;
  for (int i = 0, k = 0; i < 4; ++i) wxyz[i] = i == chart.dropped_index ? dropped : kept[k++];
  return Eigen::Quaterniond(wxyz[0], wxyz[1], wxyz[2], wxyz[3]).normalized();
}

Rigid3d PoseFromParams(const Vec6& p, const Rigid3d& reference) {
  const Rigid3d increment(FromChart(p.head<3>(), QuaternionChart{0}), p.tail<3>());
  return increment * reference;
}

Vec6 ParamsFromPose(const Rigid3d& pose, const Rigid3d& reference) {
  const Rigid3d increment = pose * reference.Inverse();
  Vec6 p;
  p.head<3>() = ToChart(increment.rotation, QuaternionChart{0});
  p.tail<3>() = increment.translation;
  return p;
}

}  // namespace lensqc::registration
