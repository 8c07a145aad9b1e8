#include "registration/pose_params.h"

#include <gtest/gtest.h>

#include <random>

#include "test_util.h"

namespace lensqc::registration {
namespace {

Eigen::Quaterniond RandomQuaternion(std::mt19937_64& rng) {
  std::normal_distribution<double> g;
  return Eigen::Quaterniond(g(rng), g(rng), g(rng), g(rng)).normalized();
}

TEST(QuaternionChart, DropsTheLargestComponent) {
  auto rng = testing::Rng(1);
  for (int k = 0; k < 200; ++k) {
    const Eigen::Quaterniond q = RandomQuaternion(rng);
    const QuaternionChart chart = ChooseChart(q);
    const Eigen::Vector4d c(q.w(), q.x(), q.y(), q.z());
    for (int i = 0; i < 4; ++i) EXPECT_GE(std::abs(c[chart.dropped_index]), std::abs(c[i]));
    // Every kept component is at most 1/sqrt(2)... the dropped one at least 1/2.
    EXPECT_GE(std::abs(c[chart.dropped_index]), 0.5 - 1e-15);
  }
}

TEST(QuaternionChart, RoundTripIsTheSameRotation) {
  auto rng = testing::Rng(2);
  for (int k = 0; k < 200; ++k) {
    const Eigen::Quaterniond q = RandomQuaternion(rng);
    const QuaternionChart chart = ChooseChart(q);
    const Eigen::Quaterniond back = FromChart(ToChart(q, chart), chart);
    EXPECT_LT(std::abs(std::abs(back.dot(q)) - 1.0), 1e-14);
    EXPECT_LT(back.angularDistance(q), 1e-7);
  }
}

TEST(QuaternionChart, OutsideTheChartStillGivesARotation) {
  const Eigen::Quaterniond q = FromChart(Eigen::Vector3d(2, 0, 0), QuaternionChart{0});
  EXPECT_NEAR(q.norm(), 1.0, 1e-15);
  EXPECT_NEAR(std::abs(q.x()), 1.0, 1e-15);
}

TEST(PoseParams, ZeroIsTheReference) {
  const Rigid3d ref = Rigid3d::FromAxisAngle(Vec3(1, -2, 0.5), 2.5, Vec3(10, -3, 7));
  EXPECT_TRUE(testing::PosesNear(PoseFromParams(Vec6::Zero(), ref), ref, 1e-12, 1e-9));
}

TEST(PoseParams, RoundTripAboutArbitraryReferences) {
  auto rng = testing::Rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int k = 0; k < 100; ++k) {
    const Rigid3d ref(RandomQuaternion(rng), Vec3(u(rng), u(rng), u(rng)) * 50);
    // Increments up to about 90 deg: the dropped w stays the largest component.
    Vec6 p;
    p << 0.4 * u(rng), 0.4 * u(rng), 0.4 * u(rng), 10 * u(rng), 10 * u(rng), 10 * u(rng);
    const Rigid3d pose = PoseFromParams(p, ref);
    const Vec6 back = ParamsFromPose(pose, ref);
    EXPECT_LT((back - p).cwiseAbs().maxCoeff(), 1e-12)
        << back.transpose() << " vs " << p.transpose();
    const Rigid3d increment = pose * ref.Inverse();
    EXPECT_EQ(ChooseChart(increment.rotation).dropped_index, 0);
    // And back from any pose: ParamsFromPose then PoseFromParams reproduces it.
    const Rigid3d other(RandomQuaternion(rng), Vec3(u(rng), u(rng), u(rng)) * 50);
    EXPECT_TRUE(
        testing::PosesNear(PoseFromParams(ParamsFromPose(other, ref), ref), other, 1e-9, 1e-6));
  }
}

TEST(PoseParams, PhysicalUnits) {
  // A small rotation of a rad about z is about a/2 in the z component; translations are in mm.
  const Rigid3d pose = PoseFromParams((Vec6() << 0, 0, 0.001, 1, 2, 3).finished(), Rigid3d());
  EXPECT_NEAR(RotationAngleRad(pose), 0.002, 1e-9);
  EXPECT_LT((pose.translation - Vec3(1, 2, 3)).norm(), 1e-15);
  // The rotation is about the target frame's origin: the origin maps onto the translation.
  EXPECT_LT((pose * Vec3::Zero() - Vec3(1, 2, 3)).norm(), 1e-15);
}

}  // namespace
}  // namespace lensqc::registration
