// The design's symmetries found from the design alone: a toric's half turn, none for a
// progressive or a freeform; a sphere's rotations about its centre and a torus's slide along its
// weaker meridian are symmetry directions, a translation of either is not.
#include "qc/lens/design_symmetry.h"

#include <gtest/gtest.h>

#include <cmath>

#include "common/analytic_surfaces.h"
#include "nurbs/sample_designs.h"

namespace lensqc::qc {
namespace {

TEST(DesignSymmetry, HalfTurnOfTorusSphereAndAsphereButNotOfAProgressive) {
  EXPECT_TRUE(HasHalfTurnSymmetry(testing::TestToric()));
  EXPECT_TRUE(HasHalfTurnSymmetry(testing::TestSphere()));
  EXPECT_TRUE(HasHalfTurnSymmetry(testing::TestAsphere()));
  EXPECT_FALSE(HasHalfTurnSymmetry(testing::TestFreeform()));

  nurbs::SampleDesignSpec toric;
  toric.kind = nurbs::SampleDesignKind::kToric;
  toric.axis_deg = 37;  // any axis: the half turn is about z
  EXPECT_TRUE(HasHalfTurnSymmetry(*nurbs::MakeSampleDesign(toric)));
  nurbs::SampleDesignSpec pal;
  pal.kind = nurbs::SampleDesignKind::kProgressive;
  const auto progressive = nurbs::MakeSampleDesign(pal);
  EXPECT_FALSE(HasHalfTurnSymmetry(*progressive));
  const Rigid3d half_turn = Rigid3d::FromAxisAngle(Vec3::UnitZ(), M_PI, Vec3::Zero());
  EXPECT_GT(SymmetryDefectUm(*progressive, half_turn), 100.0);  // the add is 2 D: far off
}

TEST(DesignSymmetry, RotationsAboutASpheresCentreAreSymmetries) {
  const auto sphere = testing::TestSphere();  // R 88 mm, apex at the origin: centre (0, 0, -88)
  const Vec3 centre(0, 0, -88);
  for (const Vec3& axis : {Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, 0, 1), Vec3(1, 2, 3)}) {
    const Vec3 omega = axis.normalized();
    EXPECT_TRUE(IsSymmetryDirection(sphere, omega, centre.cross(omega))) << axis.transpose();
    // About an axis through the apex: the sphere moves off itself, unless the axis is z (which
    // passes through the centre too).
    EXPECT_EQ(IsSymmetryDirection(sphere, omega, Vec3::Zero()), axis == Vec3(0, 0, 1))
        << axis.transpose();
  }
  EXPECT_FALSE(IsSymmetryDirection(sphere, Vec3::Zero(), Vec3::UnitX()));
  EXPECT_FALSE(IsSymmetryDirection(sphere, Vec3::Zero(), Vec3::UnitZ()));
}

TEST(DesignSymmetry, ATorusSlidesAlongItsWeakerMeridianOnly) {
  // TestToric: Rx 100 (weaker, xz), Ry 80: a surface of revolution about the line parallel to y
  // through (0, 0, -100); turning about it slides the torus along x, its weaker meridian.
  const auto torus = testing::TestToric();
  const Vec3 sweep_axis_point(0, 0, -100);
  EXPECT_TRUE(IsSymmetryDirection(torus, Vec3::UnitY(), sweep_axis_point.cross(Vec3::UnitY())));
  EXPECT_FALSE(IsSymmetryDirection(torus, Vec3::UnitX(), Vec3(0, 0, -80).cross(Vec3::UnitX())));
  EXPECT_FALSE(IsSymmetryDirection(torus, Vec3::UnitZ(), Vec3::Zero()));
  EXPECT_FALSE(IsSymmetryDirection(torus, Vec3::Zero(), Vec3::UnitX()));
}

}  // namespace
}  // namespace lensqc::qc
