#include "core/rigid3.h"

#include <gtest/gtest.h>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc {
namespace {

TEST(Rigid3d, InverseComposesToIdentity) {
  const Rigid3d b_from_a = Rigid3d::FromAxisAngle(Vec3(1, 2, 3), 0.3, Vec3(4, -5, 6));
  const Rigid3d a_from_a = b_from_a.Inverse() * b_from_a;
  EXPECT_TRUE(testing::PosesNear(a_from_a, Rigid3d(), 1e-9, 1e-9));
  const Vec3 x(0.5, 1.5, -2.5);
  EXPECT_LT((b_from_a.Inverse() * (b_from_a * x) - x).norm(), 1e-12);
}

TEST(Rigid3d, CompositionOrderIsFrameOrder) {
  const Rigid3d c_from_b = Rigid3d::FromAxisAngle(Vec3::UnitZ(), 0.5, Vec3(1, 0, 0));
  const Rigid3d b_from_a = Rigid3d::FromAxisAngle(Vec3::UnitX(), -0.2, Vec3(0, 2, 0));
  const Vec3 x_in_a(1, 2, 3);
  EXPECT_LT(((c_from_b * b_from_a) * x_in_a - c_from_b * (b_from_a * x_in_a)).norm(), 1e-12);
}

TEST(Rigid3d, MatrixRoundTrip) {
  const Rigid3d t = Rigid3d::FromAxisAngle(Vec3(0.2, -1, 0.4), 1.1, Vec3(-3, 7, 0.25));
  const Rigid3d back = Rigid3d::FromMatrix4(t.ToMatrix4());
  EXPECT_TRUE(testing::PosesNear(t, back, 1e-9, 1e-9));
}

TEST(Rigid3d, RejectsNonRigidMatrices) {
  Mat4 scaled = Mat4::Identity();
  scaled(0, 0) = 1.01;
  EXPECT_THROW(Rigid3d::FromMatrix4(scaled), InvalidInputError);
  Mat4 mirrored = Mat4::Identity();
  mirrored(2, 2) = -1;
  EXPECT_THROW(Rigid3d::FromMatrix4(mirrored), InvalidInputError);
  Mat4 projective = Mat4::Identity();
  projective(3, 0) = 0.5;
  EXPECT_THROW(Rigid3d::FromMatrix4(projective), InvalidInputError);
}

TEST(Rigid3d, RotationAngle) {
  EXPECT_NEAR(RotationAngleRad(Rigid3d::FromAxisAngle(Vec3::UnitY(), 0.7, Vec3::Zero())), 0.7,
              1e-12);
}

// The twist about z of a rotation that also tilts: the swing leaves it, the range is (-pi, pi].
TEST(Rigid3d, TwistAboutZIgnoresTheSwingAndWraps) {
  const Rigid3d tilt = Rigid3d::FromAxisAngle(Vec3::UnitX(), 0.05, Vec3(1, 2, 3));
  for (double deg : {0.0, 30.0, 170.0, -179.0, 180.0}) {
    const Rigid3d twist = Rigid3d::FromAxisAngle(Vec3::UnitZ(), deg * M_PI / 180, Vec3::Zero());
    const double expected = deg == 180.0 ? M_PI : deg * M_PI / 180;
    EXPECT_NEAR(TwistAboutZRad(tilt * twist), expected, 1e-12) << deg;
  }
  EXPECT_NEAR(TwistAboutZRad(Rigid3d::FromAxisAngle(Vec3::UnitZ(), 1.5 * M_PI, Vec3::Zero())),
              -0.5 * M_PI, 1e-12);
}

}  // namespace
}  // namespace lensqc
