#include "core/iso10110_5.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc {
namespace {

constexpr double kRadiusMm = 30.0;  // the raster's radius: a 60 mm aperture

template <class F>
std::vector<double> UnitValues(const std::vector<Vec2>& p, F f) {
  std::vector<double> v;
  for (const Vec2& q : p) v.push_back(f(q.x() / kRadiusMm, q.y() / kRadiusMm));
  return v;
}

double RmsAboutMean(const std::vector<double>& v) {
  double m = 0, s = 0;
  for (double x : v) m += x;
  m /= static_cast<double>(v.size());
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size()));
}

double Rms(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x * x;
  return std::sqrt(s / static_cast<double>(v.size()));
}

TEST(Iso10110, PurePowerIsSagittaErrorOnly) {
  const auto p = testing::DiskRaster(1.0, kRadiusMm);
  const double power = -1.7;  // µm at the edge relative to the centre, plus a piston and a tilt
  const auto d = UnitValues(
      p, [&](double x, double y) { return 0.3 + 0.2 * x - 0.4 * y + power * (x * x + y * y); });
  const Iso10110Figures f = ComputeIso10110Figures(p, d, {.radius_mm = kRadiusMm});
  EXPECT_NEAR(f.sagitta_error_um, power, 1e-12);
  EXPECT_LT(f.irregularity_pv_um, 1e-12);
  EXPECT_LT(f.rotational_irregularity_pv_um, 1e-12);
  EXPECT_LT(f.rms_irregularity_um, 1e-12);
  EXPECT_LT(f.rms_asymmetric_um, 1e-12);
  // After piston and tilt, the power term about its mean (a symmetric raster: no tilt in it).
  EXPECT_NEAR(
      f.rms_total_um,
      RmsAboutMean(UnitValues(p, [&](double x, double y) { return power * (x * x + y * y); })),
      1e-12);
  EXPECT_EQ(f.count, 2821u);
}

TEST(Iso10110, PureAstigmatismIsNonRotationalIrregularity) {
  const auto p = testing::DiskRaster(1.0, kRadiusMm);
  const double a = 0.9;
  const auto d = UnitValues(p, [&](double x, double y) { return a * (x * x - y * y); });
  const Iso10110Figures f = ComputeIso10110Figures(p, d, {.radius_mm = kRadiusMm});
  EXPECT_NEAR(f.sagitta_error_um, 0.0, 1e-12);
  EXPECT_NEAR(f.irregularity_pv_um, 2 * a, 1e-12);  // +a on the x axis, -a on the y axis
  EXPECT_LT(f.rotational_irregularity_pv_um, 1e-12);
  EXPECT_NEAR(f.rms_irregularity_um, Rms(d), 1e-12);
  EXPECT_NEAR(f.rms_asymmetric_um, Rms(d), 1e-12);
  EXPECT_NEAR(f.rms_total_um, Rms(d), 1e-12);
  EXPECT_NEAR(f.rms_asymmetric_um, a / std::sqrt(6), 0.01);  // the continuous disk's value
}

TEST(Iso10110, PureSphericalIsRotationalIrregularity) {
  const auto p = testing::DiskRaster(1.0, kRadiusMm);
  const double s = 0.25;  // Z12 coefficient, µm
  const auto d = UnitValues(p, [&](double x, double y) {
    const double r2 = x * x + y * y;
    return s * std::sqrt(5) * (6 * r2 * r2 - 6 * r2 + 1);
  });
  const Iso10110Figures f = ComputeIso10110Figures(p, d, {.radius_mm = kRadiusMm});
  // Z12 is orthogonal to the sphere's 1 and rho^2 on the disk; on the 1 mm raster (its ragged
  // rim) only to 3 % of s: a power term of 0.027 s is taken out of it.
  EXPECT_NEAR(f.sagitta_error_um, 0.0, 0.04 * s);
  EXPECT_NEAR(f.irregularity_pv_um, 1.5 * std::sqrt(5) * s,
              0.02 * s);  // Z12 from -1/2 to 1 (x sqrt 5)
  EXPECT_NEAR(f.rotational_irregularity_pv_um, f.irregularity_pv_um, 1e-12);
  EXPECT_LT(f.rms_asymmetric_um, 1e-12);
  EXPECT_NEAR(f.rms_irregularity_um, s, 0.01 * s);
}

TEST(Iso10110, SumsSeparate) {
  const auto p = testing::DiskRaster(1.0, kRadiusMm);
  const double power = 1.0, a = 0.5, s = 0.2;
  const auto astig = UnitValues(p, [&](double x, double y) { return a * 2 * x * y; });
  const auto d = UnitValues(p, [&](double x, double y) {
    const double r2 = x * x + y * y;
    return power * r2 + a * 2 * x * y + s * std::sqrt(5) * (6 * r2 * r2 - 6 * r2 + 1);
  });
  const Iso10110Figures f = ComputeIso10110Figures(p, d, {.radius_mm = kRadiusMm});
  EXPECT_NEAR(f.sagitta_error_um, power, 0.04 * s);    // the raster's share of Z12, as above
  EXPECT_NEAR(f.rms_asymmetric_um, Rms(astig), 1e-9);  // the oblique astigmatism alone
  EXPECT_NEAR(f.rotational_irregularity_pv_um, 1.5 * std::sqrt(5) * s, 0.02 * s);
  EXPECT_NEAR(f.rms_irregularity_um, std::hypot(Rms(astig), s), 0.02 * s);
}

// A scanner's raster (0.14 mm: 144 000 points, beyond the 131 072 that go through the Gram
// matrix) gives the figures the 1 mm raster's QR gives for the same sum, to rounding.
TEST(Iso10110, AScannerSizedRasterSolvesThroughItsGramMatrixToTheSameFigures) {
  const double power = 1.0, a = 0.5, s = 0.2;
  auto sum = [&](const std::vector<Vec2>& p) {
    return UnitValues(p, [&](double x, double y) {
      const double r2 = x * x + y * y;
      return 0.3 - 0.1 * y + power * r2 + a * 2 * x * y +
             s * std::sqrt(5) * (6 * r2 * r2 - 6 * r2 + 1);
    });
  };
  const auto dense = testing::DiskRaster(0.14, kRadiusMm);
  ASSERT_GT(dense.size(), 131072u);
  const Iso10110Figures f = ComputeIso10110Figures(dense, sum(dense), {.radius_mm = kRadiusMm});
  // The dense raster's ragged rim is finer: Z12's share of the power is smaller than at 1 mm.
  EXPECT_NEAR(f.sagitta_error_um, power, 0.01 * s);
  EXPECT_NEAR(f.rotational_irregularity_pv_um, 1.5 * std::sqrt(5) * s, 0.01 * s);
  EXPECT_NEAR(f.rms_asymmetric_um, Rms(UnitValues(dense, [&](double x, double y) {
                return a * 2 * x * y;
              })), 1e-9);
  // The same set through the QR (its first 131 072 points are a different set: compare the
  // pure-power case, whose answer is exact on any set).
  const auto pure = UnitValues(dense, [&](double x, double y) { return 0.2 * x + power * (x * x + y * y); });
  const Iso10110Figures g = ComputeIso10110Figures(dense, pure, {.radius_mm = kRadiusMm});
  EXPECT_NEAR(g.sagitta_error_um, power, 1e-12);
  EXPECT_LT(g.irregularity_pv_um, 1e-11);
  EXPECT_LT(g.rms_asymmetric_um, 1e-12);
}

TEST(Iso10110, NotationRoundsUp) {
  Iso10110Figures f;
  f.sagitta_error_um = -1.2341;
  f.irregularity_pv_um = 0.5;
  f.rotational_irregularity_pv_um = 0.0121;
  f.rms_total_um = 0.61;
  f.rms_irregularity_um = 0.1205;
  f.rms_asymmetric_um = 0.0339999999;
  EXPECT_EQ(f.Notation(), "3/1.235(0.500/0.013) RMSt<0.610; RMSi<0.121; RMSa<0.034");
}

TEST(Iso10110, BadInputIsRefused) {
  EXPECT_THROW(ComputeIso10110Figures({Vec2(0, 0)}, {1.0, 2.0}), InvalidInputError);
  EXPECT_THROW(ComputeIso10110Figures({Vec2(0, 0), Vec2(1, 0)}, {1.0, 2.0}), InvalidInputError);
  EXPECT_THROW(ComputeIso10110Figures(testing::DiskRaster(1.0, kRadiusMm),
                                      std::vector<double>(2821), {.radial_order = 3}),
               InvalidInputError);
}

}  // namespace
}  // namespace lensqc
