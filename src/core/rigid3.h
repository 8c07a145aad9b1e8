// A rigid transform named by its frames: `b_from_a` maps a point given in frame a into frame b,
//   x_in_b = rotation * x_in_a + translation.
// Compose as c_from_a = c_from_b * b_from_a. Never pass a bare matrix through an API.
#pragma once

#include <string>

#include "core/geometry.h"

namespace lensqc {

struct Rigid3d {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // unit quaternion
  Vec3 translation = Vec3::Zero();                               // mm (or the input's unit)

  Rigid3d() = default;
  Rigid3d(const Eigen::Quaterniond& q, const Vec3& t) : rotation(q.normalized()), translation(t) {}

  Vec3 operator*(const Vec3& x) const { return rotation * x + translation; }
  Rigid3d operator*(const Rigid3d& a_from_x) const {
    return Rigid3d(rotation * a_from_x.rotation, rotation * a_from_x.translation + translation);
  }
  Rigid3d Inverse() const;

  Mat3 RotationMatrix() const { return rotation.toRotationMatrix(); }
  Mat4 ToMatrix4() const;
  Mat34 ToMatrix3x4() const;

  // Throws InvalidInputError if the 3x3 block is not a rotation within `tolerance` (orthonormal,
  // determinant +1) or the last row is not (0 0 0 1). `what` names the source in the message.
  static Rigid3d FromMatrix4(const Mat4& m, const std::string& what = "transform",
                             double tolerance = 1e-6);
  static Rigid3d FromAxisAngle(const Vec3& axis, double angle_rad, const Vec3& translation);
};

// Rotation angle of the transform's rotation part, in [0, pi].
double RotationAngleRad(const Rigid3d& t);

// The twist of the rotation part about z (swing-twist decomposition: 2 atan2(q_z, q_w)),
// counter-clockwise seen from +z, in (-pi, pi].
double TwistAboutZRad(const Rigid3d& t);

}  // namespace lensqc
