#include "core/rigid3.h"

#include <cmath>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc {

Rigid3d Rigid3d::Inverse() const {
  const Eigen::Quaterniond inv = rotation.conjugate();
  return Rigid3d(inv, -(inv * translation));
}

Mat4 Rigid3d::ToMatrix4() const {
  Mat4 m = Mat4::Identity();
  m.topLeftCorner<3, 3>() = RotationMatrix();
  m.topRightCorner<3, 1>() = translation;
  return m;
}

Mat34 Rigid3d::ToMatrix3x4() const { return ToMatrix4().topRows<3>(); }

Rigid3d Rigid3d::FromMatrix4(const Mat4& m, const std::string& what, double tolerance) {
  if (!m.allFinite()) throw InvalidInputError(what + ": matrix has non-finite entries");
  const Mat3 r = m.topLeftCorner<3, 3>();
  const double orth = (r.transpose() * r - Mat3::Identity()).cwiseAbs().maxCoeff();
  if (orth > tolerance)
    throw InvalidInputError(Str(what, ": rotation part is not orthonormal (error ", orth, ")"));
  if (r.determinant() < 0) throw InvalidInputError(what + ": rotation part is a reflection");
  const Eigen::Vector4d last = m.row(3).transpose();
  if ((last - Eigen::Vector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > tolerance)
    throw InvalidInputError(what + ": last row must be 0 0 0 1");
  return Rigid3d(Eigen::Quaterniond(r), m.topRightCorner<3, 1>());
}

Rigid3d Rigid3d::FromAxisAngle(const Vec3& axis, double angle_rad, const Vec3& translation) {
  return Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(angle_rad, axis.normalized())), translation);
}

double RotationAngleRad(const Rigid3d& t) {
  const double w = std::min(1.0, std::abs(t.rotation.normalized().w()));
  return 2.0 * std::acos(w);
}

double TwistAboutZRad(const Rigid3d& t) {
  const Eigen::Quaterniond q = t.rotation.normalized();
  double a = 2.0 * std::atan2(q.z(), q.w());  // (-2 pi, 2 pi]
  if (a > M_PI) a -= 2 * M_PI;
  if (a <= -M_PI) a += 2 * M_PI;
  return a;
}

}  // namespace lensqc
