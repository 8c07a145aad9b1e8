#include "core/power.h"

#include <gtest/gtest.h>

#include "core/errors.h"

namespace lensqc {
namespace {

TEST(SurfacePower, SphereOf88_33mmAtIndex1_53IsSixDioptres) {
  SurfaceCurvature c;
  c.k1 = c.k2 = 1.0 / 88.33;
  c.umbilic = true;
  const SurfacePower p = PowerFromCurvature(c, 1.53);
  EXPECT_NEAR(p.mean_sphere_dpt, 6.0, 1e-3);
  EXPECT_EQ(p.cylinder_dpt, 0.0);
}

TEST(SurfacePower, ToricCylinderAndTaboAxis) {
  SurfaceCurvature c;
  c.k1 = 1.0 / 80.0;  // along x
  c.k2 = 1.0 / 100.0; // along y
  c.dir1 = Vec3::UnitX();
  c.dir2 = Vec3::UnitY();
  const SurfacePower p = PowerFromCurvature(c, 1.5);
  EXPECT_NEAR(p.cylinder_dpt, 0.5 * (1.0 / 80 - 1.0 / 100) * 1000, 1e-12);
  EXPECT_NEAR(p.mean_sphere_dpt, 0.5 * 0.5 * (1.0 / 80 + 1.0 / 100) * 1000, 1e-12);
  EXPECT_NEAR(p.axis_deg, 90.0, 1e-9);  // plus-cylinder axis along the weaker meridian
}

TEST(SurfacePower, AxisIsTaboHalfCircle) {
  EXPECT_NEAR(TaboAxisDeg(Vec3(1, 1, 0)), 45.0, 1e-12);
  EXPECT_NEAR(TaboAxisDeg(Vec3(-1, -1, 0)), 45.0, 1e-12);
  EXPECT_NEAR(TaboAxisDeg(Vec3(-1, 1, 0)), 135.0, 1e-12);
  EXPECT_NEAR(TaboAxisDeg(Vec3(-1, 0, 0)), 0.0, 1e-12);
}

TEST(SurfacePower, RejectsImpossibleIndex) {
  EXPECT_THROW(ValidateRefractiveIndex(0.9), InvalidInputError);
  EXPECT_THROW(ValidateRefractiveIndex(std::nan("")), InvalidInputError);
  EXPECT_NO_THROW(ValidateRefractiveIndex(1.74));
}

}  // namespace
}  // namespace lensqc
