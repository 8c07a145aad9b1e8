// Plain geometric types shared by every module. Lengths are millimetres unless a name says otherwise.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <limits>

namespace lensqc {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Mat4 = Eigen::Matrix4d;
using Mat34 = Eigen::Matrix<double, 3, 4>;

// Axis-aligned bounding box. Empty until the first point is added.
struct Aabb {
  Vec3 min = Vec3::Constant(std::numeric_limits<double>::infinity());
  Vec3 max = Vec3::Constant(-std::numeric_limits<double>::infinity());

  bool Empty() const { return (min.array() > max.array()).any(); }
  void Extend(const Vec3& p) {
    min = min.cwiseMin(p);
    max = max.cwiseMax(p);
  }
  void Extend(const Aabb& other) {
    if (other.Empty()) return;
    Extend(other.min);
    Extend(other.max);
  }
  Vec3 Center() const { return 0.5 * (min + max); }
  Vec3 Extent() const { return Empty() ? Vec3::Zero() : Vec3(max - min); }
  double Diagonal() const { return Extent().norm(); }
};

// Axis-aligned box in a surface's parameter plane (u, v).
struct UvBox {
  Vec2 min = Vec2::Zero();
  Vec2 max = Vec2::Zero();
  Vec2 Center() const { return 0.5 * (min + max); }
  Vec2 Clamp(const Vec2& uv) const { return uv.cwiseMax(min).cwiseMin(max); }
  bool Contains(const Vec2& uv, double tol = 0.0) const {
    return (uv.array() >= min.array() - tol).all() && (uv.array() <= max.array() + tol).all();
  }
};

}  // namespace lensqc
