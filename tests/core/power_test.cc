#include "core/power.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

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
  c.k1 = 1.0 / 80.0;   // along x
  c.k2 = 1.0 / 100.0;  // along y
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

TEST(PowerVector, KnownConversions) {
  // Plus cylinder 2 D at axis 0: the stronger power (S + C) along 90 deg, so J0 = -C/2.
  SurfacePower p;
  p.mean_sphere_dpt = 3.0;
  p.cylinder_dpt = 2.0;
  p.axis_deg = 0.0;
  PowerVector v = ToPowerVector(p);
  EXPECT_NEAR(v.m_dpt, 3.0, 1e-15);
  EXPECT_NEAR(v.j0_dpt, -1.0, 1e-15);
  EXPECT_NEAR(v.j45_dpt, 0.0, 1e-15);
  EXPECT_NEAR(SphereOf(v), 2.0, 1e-15);
  p.axis_deg = 90.0;
  v = ToPowerVector(p);
  EXPECT_NEAR(v.j0_dpt, 1.0, 1e-15);
  EXPECT_NEAR(v.j45_dpt, 0.0, 1e-15);
  p.axis_deg = 45.0;
  v = ToPowerVector(p);
  EXPECT_NEAR(v.j0_dpt, 0.0, 1e-15);
  EXPECT_NEAR(v.j45_dpt, -1.0, 1e-15);
  // The tensor reading: P_xx = S + C sin^2(0 - a), P_yy = S + C sin^2(90 - a), P_xy from 45 deg.
  p.axis_deg = 30.0;
  v = ToPowerVector(p);
  const double s = 2.0, c = 2.0, a = 30.0 * M_PI / 180;
  const double pxx = s + c * std::pow(std::sin(-a), 2), pyy = s + c * std::pow(std::cos(a), 2);
  const double p45 = s + c * std::pow(std::sin(M_PI / 4 - a), 2);
  EXPECT_NEAR(v.j0_dpt, 0.5 * (pxx - pyy), 1e-14);
  EXPECT_NEAR(v.j45_dpt, p45 - 0.5 * (pxx + pyy), 1e-14);
}

TEST(PowerVector, FromPowerVectorInvertsEveryAxis) {
  for (double axis = 0; axis < 180; axis += 7.5) {
    SurfacePower p;
    p.mean_sphere_dpt = -1.25;
    p.cylinder_dpt = 0.75;
    p.axis_deg = axis;
    const SurfacePower q = FromPowerVector(ToPowerVector(p));
    EXPECT_NEAR(q.mean_sphere_dpt, -1.25, 1e-14);
    EXPECT_NEAR(q.cylinder_dpt, 0.75, 1e-14);
    EXPECT_NEAR(q.axis_deg, axis, 1e-12) << axis;
  }
  const SurfacePower none = FromPowerVector(PowerVector{2.0, 0.0, 0.0});
  EXPECT_EQ(none.cylinder_dpt, 0.0);
  EXPECT_EQ(none.axis_deg, 0.0);
}

TEST(PowerVector, CurvatureRoundTripMatchesPrincipalPowers) {
  SurfaceCurvature c;
  c.k1 = 1.0 / 80.0;
  c.k2 = 1.0 / 100.0;
  c.dir1 = Vec3(std::cos(0.3), std::sin(0.3), 0);
  c.dir2 = Vec3(-std::sin(0.3), std::cos(0.3), 0);
  const PowerVector v = ToPowerVector(c, 1.5);
  const SurfacePower p = PowerFromCurvature(c, 1.5);
  const SurfacePower q = FromPowerVector(v);
  EXPECT_NEAR(q.cylinder_dpt, p.cylinder_dpt, 1e-12);
  EXPECT_NEAR(q.axis_deg, p.axis_deg, 1e-9);
  EXPECT_NEAR(q.axis_deg, 0.3 * 180 / M_PI + 90, 1e-9);  // the weaker meridian
}

TEST(PowerVector, RotatedAxisGivesTwoCSinOfTheRotation) {
  SurfacePower d;
  d.mean_sphere_dpt = 4.0;
  d.cylinder_dpt = 1.5;
  d.axis_deg = 175.0;
  SurfacePower m = d;
  m.axis_deg = 3.0;  // 8 deg further, across the 180/0 wrap
  const PowerError e = VectorDifference(ToPowerVector(m), ToPowerVector(d));
  EXPECT_NEAR(e.mean_sphere_error_dpt, 0.0, 1e-14);
  EXPECT_NEAR(e.cylinder_error_dpt, 2 * 1.5 * std::sin(8 * M_PI / 180), 1e-12);
  // The difference cylinder's axis lies 45 deg beyond the mean axis (179 deg) + 90: 179 + 45.
  EXPECT_NEAR(e.cylinder_error_axis_deg, std::fmod(179.0 + 45.0, 180.0), 1e-9);
  EXPECT_NEAR(AxisDifferenceDeg(m.axis_deg, d.axis_deg), 8.0, 1e-12);
  EXPECT_NEAR(AxisDifferenceDeg(d.axis_deg, m.axis_deg), -8.0, 1e-12);
  EXPECT_NEAR(AxisDifferenceDeg(90.0, 0.0), 90.0, 1e-12);
  EXPECT_NEAR(AxisDifferenceDeg(0.0, 90.0), 90.0, 1e-12);
  // Only a cylinder change: the difference is the change itself, at the same axis.
  m = d;
  m.cylinder_dpt = 1.75;
  const PowerError f = VectorDifference(ToPowerVector(m), ToPowerVector(d));
  EXPECT_NEAR(f.cylinder_error_dpt, 0.25, 1e-12);
  EXPECT_NEAR(f.cylinder_error_axis_deg, 175.0, 1e-9);
}

// Noise alone: the power-vector difference has zero mean in every component, while the
// difference of cylinder magnitudes of a nearly spherical design is biased upwards by the noise.
TEST(PowerVector, NoiseOnlyPairsShowNoBiasUnlikeTheDifferenceOfMagnitudes) {
  std::mt19937 rng(14);
  const double sigma = 0.03;  // per-component power noise, D
  std::normal_distribution<double> noise(0.0, sigma);
  SurfacePower design;
  design.mean_sphere_dpt = 5.0;
  design.cylinder_dpt = 0.02;  // below the noise: the case where magnitudes mislead
  design.axis_deg = 20.0;
  const PowerVector dv = ToPowerVector(design);
  const int n = 20000;
  double sum_m = 0, sum_j0 = 0, sum_j45 = 0, sum_magnitudes = 0;
  for (int i = 0; i < n; ++i) {
    const PowerVector mv{dv.m_dpt + noise(rng), dv.j0_dpt + noise(rng), dv.j45_dpt + noise(rng)};
    const PowerError e = VectorDifference(mv, dv);
    sum_m += e.delta.m_dpt;
    sum_j0 += e.delta.j0_dpt;
    sum_j45 += e.delta.j45_dpt;
    sum_magnitudes += FromPowerVector(mv).cylinder_dpt - design.cylinder_dpt;
  }
  const double standard_error = sigma / std::sqrt(n);  // of a component's mean
  EXPECT_LT(std::abs(sum_m / n), 4 * standard_error);
  EXPECT_LT(std::abs(sum_j0 / n), 4 * standard_error);
  EXPECT_LT(std::abs(sum_j45 / n), 4 * standard_error);
  // The vector mean of the differences is a cylinder error of about 2 * standard_error at most.
  EXPECT_LT(2 * std::hypot(sum_j0 / n, sum_j45 / n), 8 * standard_error);
  // 2 |J| of a 2-D Gaussian of sigma 0.03 D per component (about a J of only 0.01 D) has a mean
  // near 2 sigma sqrt(pi/2) = 0.075 D: less the design's 0.02 D, a bias of about +0.057 D.
  EXPECT_GT(sum_magnitudes / n, 0.05);
  EXPECT_GT(sum_magnitudes / n, 100 * standard_error);
}

}  // namespace
}  // namespace lensqc
