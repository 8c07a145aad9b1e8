#include "core/zernike.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc {
namespace {

constexpr double kR = 30.0;  // fit radius, mm: a 60 mm aperture

template <class F>
std::vector<double> Values(const std::vector<Vec2>& p, F f) {
  std::vector<double> v;
  for (const Vec2& q : p) v.push_back(f(q.x(), q.y()));
  return v;
}

TEST(Zernike, OsaIndexAndNames) {
  EXPECT_EQ(ZernikeTermCount(8), 45);
  EXPECT_EQ(ZernikeTermCount(6), 28);
  for (int j = 0; j < 66; ++j) {
    const ZernikeIndex z = ZernikeNm(j);
    EXPECT_EQ(ZernikeJ(z.n, z.m), j);
  }
  EXPECT_EQ(ZernikeNm(4).n, 2);
  EXPECT_EQ(ZernikeNm(4).m, 0);
  EXPECT_EQ(ZernikeNm(5).m, 2);
  EXPECT_EQ(ZernikeNm(3).m, -2);
  EXPECT_EQ(ZernikeNm(12).n, 4);
  EXPECT_EQ(ZernikeNm(12).m, 0);
  EXPECT_EQ(ZernikeName(4), "defocus");
  EXPECT_EQ(ZernikeName(12), "primary spherical");
  EXPECT_EQ(ZernikeKey(5), "astigmatism_vertical");
  EXPECT_EQ(ZernikeKey(16), "z_5_minus_3");
  EXPECT_EQ(ZernikeName(17), "Z(5,-1)");
  EXPECT_EQ(ZernikeKey(19), "z_5_3");
  EXPECT_THROW(ZernikeJ(2, 1), InvalidInputError);
  EXPECT_THROW(ZernikeNm(-1), InvalidInputError);
}

// The closed forms of ANSI Z80.28 Table 2 (a sign or angle convention error shows here).
TEST(Zernike, ClosedFormsAndSignConvention) {
  const double rho = 0.7, t = 0.4;
  EXPECT_NEAR(ZernikeValue(1, rho, t), 2 * rho * std::sin(t), 1e-14);  // tilt y
  EXPECT_NEAR(ZernikeValue(2, rho, t), 2 * rho * std::cos(t), 1e-14);  // tilt x
  EXPECT_NEAR(ZernikeValue(3, rho, t), std::sqrt(6) * rho * rho * std::sin(2 * t), 1e-14);
  EXPECT_NEAR(ZernikeValue(4, rho, t), std::sqrt(3) * (2 * rho * rho - 1), 1e-14);
  EXPECT_NEAR(ZernikeValue(5, rho, t), std::sqrt(6) * rho * rho * std::cos(2 * t), 1e-14);
  EXPECT_NEAR(ZernikeValue(7, rho, t),
              std::sqrt(8) * (3 * std::pow(rho, 3) - 2 * rho) * std::sin(t), 1e-14);
  EXPECT_NEAR(ZernikeValue(8, rho, t),
              std::sqrt(8) * (3 * std::pow(rho, 3) - 2 * rho) * std::cos(t), 1e-14);
  EXPECT_NEAR(ZernikeValue(12, rho, t), std::sqrt(5) * (6 * std::pow(rho, 4) - 6 * rho * rho + 1),
              1e-14);
  EXPECT_NEAR(ZernikeValue(24, rho, t),
              std::sqrt(7) * (20 * std::pow(rho, 6) - 30 * std::pow(rho, 4) + 12 * rho * rho - 1),
              1e-13);
}

// Orthonormality: the disk mean of Z_j Z_k by a fine polar quadrature.
TEST(Zernike, OrthonormalOnTheUnitDisk) {
  const int nr = 200, nt = 256;
  const int terms = ZernikeTermCount(8);
  Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(terms, terms);
  double area = 0;
  for (int i = 0; i < nr; ++i) {
    const double rho = (i + 0.5) / nr;
    for (int k = 0; k < nt; ++k) {
      const double t = 2 * M_PI * k / nt;
      Eigen::VectorXd z(terms);
      for (int j = 0; j < terms; ++j) z(j) = ZernikeValue(j, rho, t);
      gram += rho * z * z.transpose();
      area += rho;
    }
  }
  gram /= area;
  EXPECT_LT((gram - Eigen::MatrixXd::Identity(terms, terms)).cwiseAbs().maxCoeff(), 2e-3);
}

void ExpectOnly(const ZernikeFit& fit, int j, double expected, double tol_j, double tol_other) {
  ASSERT_EQ(fit.coefficients.size(), 45u);
  for (int k = 0; k < 45; ++k) {
    if (k == j) {
      EXPECT_NEAR(fit.Coefficient(k), expected, tol_j) << ZernikeName(k);
    } else if (k != 0) {  // the piston of a rho^2 form is its mean
      EXPECT_LT(std::abs(fit.Coefficient(k)), tol_other) << "j = " << k << " " << ZernikeName(k);
    }
  }
}

TEST(Zernike, AstigmatismGivesC5OfASqrt6) {
  const double a = 2.5;  // µm at the aperture edge
  const auto p = testing::DiskRaster(1.0, kR);
  EXPECT_EQ(p.size(), 2821u);
  const auto d = Values(p, [&](double x, double y) { return a * (x * x - y * y) / (kR * kR); });
  const ZernikeFit fit = FitZernike(p, d, {.order = 8, .radius_mm = kR});
  EXPECT_EQ(fit.count, 2821u);
  EXPECT_EQ(fit.ordering, "ANSI Z80.28 / OSA single index j");
  EXPECT_EQ(fit.normalisation, "orthonormal on the unit disk");
  ExpectOnly(fit, 5, a / std::sqrt(6), 1e-12, 1e-9);
  EXPECT_LT(std::abs(fit.Coefficient(0)), 1e-9);
  EXPECT_LT(fit.residual_rms, 1e-12);
  EXPECT_LT(fit.condition_estimate, 20);
  std::printf("order 8 on 2821 raster points: QR condition estimate %.2f\n",
              fit.condition_estimate);
  // The series reproduces the form anywhere inside.
  EXPECT_NEAR(fit.Evaluate(10, -5), a * (100 - 25) / (kR * kR), 1e-12);
}

// 0.1 um of noise, a good tactile machine: the standard error of each coefficient is 0.0019 um,
// so the 0.01 um for c5 is five standard errors.
TEST(Zernike, AstigmatismWithNoiseStaysWithinTheNoiseBound) {
  const double a = 2.5, sigma = 0.1;
  const auto p = testing::DiskRaster(1.0, kR);
  std::mt19937_64 rng = testing::Rng(15);
  std::normal_distribution<double> noise(0.0, sigma);
  const auto d =
      Values(p, [&](double x, double y) { return a * (x * x - y * y) / (kR * kR) + noise(rng); });
  const ZernikeFit fit = FitZernike(p, d, {.order = 8, .radius_mm = kR});
  // Orthonormal terms: each coefficient's standard error is about sigma / sqrt(N).
  const double se = sigma / std::sqrt(static_cast<double>(p.size()));
  ExpectOnly(fit, 5, a / std::sqrt(6), 0.01, 4.5 * se);
  EXPECT_NEAR(fit.residual_rms, sigma, 0.01);
  std::printf(
      "astigmatism 2.5 um + 0.1 um noise: c5 error %.5f um (bound 0.01), "
      "largest other |c| %.5f um (sigma/sqrt(N) %.5f)\n",
      fit.Coefficient(5) - a / std::sqrt(6),
      [&] {
        double m = 0;
        for (int k = 1; k < 45; ++k)
          if (k != 5) m = std::max(m, std::abs(fit.Coefficient(k)));
        return m;
      }(),
      se);
}

TEST(Zernike, DefocusAndComa) {
  const auto p = testing::DiskRaster(1.0, kR);
  const double dz = 1.2;  // µm: defocus rho^2 form = c0 + c4 Z4
  const auto d = Values(p, [&](double x, double y) { return dz * (x * x + y * y) / (kR * kR); });
  const ZernikeFit f = FitZernike(p, d, {.order = 8, .radius_mm = kR});
  EXPECT_NEAR(f.Coefficient(0), dz / 2, 1e-12);
  ExpectOnly(f, 4, dz / (2 * std::sqrt(3)), 1e-12, 1e-9);
  // Coma along y (j = 7) and x (j = 8) with their exact Zernike forms.
  const double cy = 0.8, cx = -0.5;
  const auto dc = Values(p, [&](double x, double y) {
    const double rho = std::hypot(x, y) / kR, t = std::atan2(y, x);
    return cy * std::sqrt(8) * (3 * std::pow(rho, 3) - 2 * rho) * std::sin(t) +
           cx * std::sqrt(8) * (3 * std::pow(rho, 3) - 2 * rho) * std::cos(t);
  });
  const ZernikeFit c = FitZernike(p, dc, {.order = 8, .radius_mm = kR});
  for (int k = 0; k < 45; ++k) {
    const double expected = k == 7 ? cy : k == 8 ? cx : 0.0;
    EXPECT_NEAR(c.Coefficient(k), expected, 1e-9) << ZernikeName(k);
  }
}

// The fit fills its rows with what the terms share worked out once and solves by blocks of rows
// (TSQR): its coefficients, residual and condition are those of a pivoted QR of ZernikeValue's
// whole matrix, to rounding (the rows' cos and sin of k theta come by the angle-sum recurrence,
// ZernikeValue's from cos(k theta): both good to some k ulp, which order 20's 231 terms on 3 000
// points amplify to 1e-11 of the coefficients). 3 000 points make one block, 20 000 several.
TEST(Zernike, BlockFitEqualsAPivotedQrOfTheWholeMatrix) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-kR, kR), noise(-1, 1);
  for (const auto& [points, order] : {std::pair{3000, 4}, std::pair{3000, 20}, std::pair{20000, 10}}) {
    std::vector<Vec2> p;
    std::vector<double> v;
    while (p.size() < static_cast<size_t>(points)) {
      const Vec2 q(u(rng), u(rng));
      if (q.norm() > kR) continue;
      p.push_back(q);
      v.push_back(0.3 * q.x() - 0.002 * q.squaredNorm() + 1e-5 * q.x() * q.y() * q.y() + noise(rng));
    }
    ZernikeFitOptions o;
    o.order = order;
    o.radius_mm = kR;
    const ZernikeFit fit = FitZernike(p, v, o);
    const int terms = ZernikeTermCount(order);
    Eigen::MatrixXd a(static_cast<Eigen::Index>(p.size()), terms);
    Eigen::VectorXd b(static_cast<Eigen::Index>(p.size()));
    for (size_t r = 0; r < p.size(); ++r) {
      const double rho = p[r].norm() / kR, theta = std::atan2(p[r].y(), p[r].x());
      for (int j = 0; j < terms; ++j) a(static_cast<Eigen::Index>(r), j) = ZernikeValue(j, rho, theta);
      b(static_cast<Eigen::Index>(r)) = v[r];
    }
    const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> whole(a);
    const Eigen::VectorXd c = whole.solve(b);
    const Eigen::VectorXd diag = whole.matrixR().diagonal().cwiseAbs();
    ASSERT_EQ(fit.coefficients.size(), static_cast<size_t>(terms));
    for (int j = 0; j < terms; ++j)
      EXPECT_NEAR(fit.coefficients[j], c(j), 1e-11 * c.cwiseAbs().maxCoeff())
          << points << " points, order " << order << ", term " << j;
    const double residual = std::sqrt((a * c - b).squaredNorm() / static_cast<double>(p.size()));
    EXPECT_NEAR(fit.residual_rms, residual, 1e-10 * residual) << points << " points";
    const double condition = diag.maxCoeff() / diag.minCoeff();
    EXPECT_NEAR(fit.condition_estimate, condition, 1e-6 * condition) << points << " points";
  }
}

// Beyond 131 072 points the fit goes through the Gram matrix of [A | b], summed over fixed
// blocks on all cores: a known sum of terms comes back to rounding, and the residual is the
// points' own.
TEST(Zernike, AScannerSizedFitThroughTheGramMatrixRecoversKnownTerms) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-kR, kR), noise(-1e-3, 1e-3);
  std::vector<Vec2> p;
  std::vector<double> v;
  const std::vector<std::pair<int, double>> terms = {{4, 0.8}, {5, -0.3}, {7, 0.05}, {12, 0.2}, {24, -0.01}};
  while (p.size() < 140000) {
    const Vec2 q(u(rng), u(rng));
    if (q.norm() > kR) continue;
    const double rho = q.norm() / kR, theta = std::atan2(q.y(), q.x());
    double value = noise(rng);
    for (const auto& [j, c] : terms) value += c * ZernikeValue(j, rho, theta);
    p.push_back(q);
    v.push_back(value);
  }
  ZernikeFitOptions o;
  o.order = 8;
  o.radius_mm = kR;
  const ZernikeFit fit = FitZernike(p, v, o);
  for (int j = 0; j < ZernikeTermCount(8); ++j) {
    double expected = 0;
    for (const auto& [k, c] : terms) expected += k == j ? c : 0.0;
    EXPECT_NEAR(fit.coefficients[static_cast<size_t>(j)], expected, 2e-5) << "term " << j;
  }
  double sum2 = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    const double r = v[i] - fit.Evaluate(p[i].x(), p[i].y());
    sum2 += r * r;
  }
  const double residual = std::sqrt(sum2 / static_cast<double>(p.size()));
  EXPECT_NEAR(fit.residual_rms, residual, 1e-6 * residual);
  EXPECT_NEAR(residual, 1e-3 / std::sqrt(3.0), 2e-5);  // the uniform noise's RMS
  EXPECT_LT(fit.condition_estimate, 10.0);
}

TEST(Zernike, PointsBeyondTheRadiusAreExcludedAndCounted) {
  auto p = testing::DiskRaster(1.0, 32.0);
  const auto d = Values(p, [](double x, double) { return x; });
  const ZernikeFit f = FitZernike(p, d, {.order = 6, .radius_mm = kR});
  EXPECT_EQ(f.count, 2821u);
  EXPECT_EQ(f.excluded_outside_radius, p.size() - 2821u);
  EXPECT_NEAR(f.Coefficient(2), kR / 2, 1e-9);  // x = (R / 2) Z2
  // Radius 0: the largest point radius.
  const auto q = testing::DiskRaster(1.0, kR);
  const ZernikeFit g =
      FitZernike(q, Values(q, [](double x, double) { return x; }), {.order = 4, .radius_mm = 0.0});
  EXPECT_DOUBLE_EQ(g.radius_mm, 30.0);
}

TEST(Zernike, BadInputIsRefused) {
  const auto p = testing::DiskRaster(5.0, kR);
  EXPECT_THROW(FitZernike(p, std::vector<double>(p.size() - 1), {}), InvalidInputError);
  EXPECT_THROW(FitZernike({Vec2(0, 0), Vec2(1, 0)}, {0.0, 1.0}, {.order = 2, .radius_mm = 1}),
               InvalidInputError);
  EXPECT_THROW(FitZernike(p, std::vector<double>(p.size()), {.order = 21}), InvalidInputError);
  // Points on one line do not determine astigmatism.
  std::vector<Vec2> line;
  for (int i = -30; i <= 30; ++i) line.emplace_back(i, 0.0);
  EXPECT_THROW(FitZernike(line, std::vector<double>(line.size()), {.order = 2, .radius_mm = 30}),
               InvalidInputError);
}

// deviations.csv as `lensqc check` writes it (docs/file-formats.md), read back by a plain
// parser here, fitted, and compared with an independent fit: normal equations over an explicitly
// built design matrix of the monomials x^a y^b (a + b <= 4) and of the closed-form Zernike terms.
TEST(Zernike, EqualsAnIndependentFitOfDeviationsCsv) {
  const auto dir = testing::ScratchDir();
  const auto csv = dir / "deviations.csv";
  {
    std::ofstream out(csv);
    out << "index,source_line,x_measured_mm,y_measured_mm,z_measured_mm,x_design_mm,y_design_mm,"
           "z_design_mm,deviation_um,outlier,in_aperture,design_mean_sphere_dpt,"
           "measured_mean_sphere_dpt,design_cylinder_dpt,measured_cylinder_dpt,"
           "mean_sphere_deviation_dpt,cylinder_deviation_dpt\n";
    std::mt19937_64 rng = testing::Rng(7);
    std::normal_distribution<double> noise(0.0, 0.2);
    int i = 0;
    for (const Vec2& q : testing::DiskRaster(1.0, kR)) {
      const double x = q.x(), y = q.y(), rho2 = (x * x + y * y) / (kR * kR);
      const double d = 0.4 + 0.3 * x / kR + 1.5 * (x * x - y * y) / (kR * kR) + 0.8 * rho2 +
                       0.6 * rho2 * rho2 + 0.2 * x * y * y / (kR * kR * kR) + noise(rng);
      const bool outlier = i % 97 == 5;
      char line[512];
      std::snprintf(line, sizeof line,
                    "%d,%d,%.6f,%.6f,-1.0,%.6f,%.6f,-0.5,%.6f,%d,1,6,6,0,0,0,0\n", i, i + 2,
                    x + 0.1, y - 0.2, x, y, outlier ? d + 40 : d, outlier ? 1 : 0);
      out << line;
      ++i;
    }
  }
  // Read: the columns by header name; outliers left out, as the check does.
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  std::vector<std::string> names;
  {
    std::stringstream s(line);
    std::string f;
    while (std::getline(s, f, ',')) names.push_back(f);
  }
  const auto col = [&](const std::string& n) {
    return static_cast<size_t>(std::find(names.begin(), names.end(), n) - names.begin());
  };
  std::vector<Vec2> p;
  std::vector<double> d;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::stringstream s(line);
    std::string v;
    while (std::getline(s, v, ',')) f.push_back(v);
    if (f[col("outlier")] == "1" || f[col("in_aperture")] != "1") continue;
    p.emplace_back(std::stod(f[col("x_design_mm")]), std::stod(f[col("y_design_mm")]));
    d.push_back(std::stod(f[col("deviation_um")]));
  }
  ASSERT_GT(p.size(), 2700u);
  const ZernikeFit fit = FitZernike(p, d, {.order = 4, .radius_mm = kR});

  // Independent 1: the closed forms of ANSI Z80.28 Table 2, normal equations.
  const auto closed = [](double x, double y) {  // x, y normalised by R
    const double r2 = x * x + y * y;
    Eigen::VectorXd z(15);
    z << 1, 2 * y, 2 * x, 2 * std::sqrt(6) * x * y, std::sqrt(3) * (2 * r2 - 1),
        std::sqrt(6) * (x * x - y * y), std::sqrt(8) * (3 * x * x * y - y * y * y),
        std::sqrt(8) * (3 * r2 - 2) * y, std::sqrt(8) * (3 * r2 - 2) * x,
        std::sqrt(8) * (x * x * x - 3 * x * y * y),
        std::sqrt(10) * 4 * (x * x * x * y - x * y * y * y),
        std::sqrt(10) * (4 * r2 - 3) * 2 * x * y, std::sqrt(5) * (6 * r2 * r2 - 6 * r2 + 1),
        std::sqrt(10) * (4 * r2 - 3) * (x * x - y * y),
        std::sqrt(10) * (x * x * x * x - 6 * x * x * y * y + y * y * y * y);
    return z;
  };
  Eigen::MatrixXd a(static_cast<Eigen::Index>(p.size()), 15);
  Eigen::VectorXd b(static_cast<Eigen::Index>(p.size()));
  for (size_t i = 0; i < p.size(); ++i) {
    a.row(static_cast<Eigen::Index>(i)) = closed(p[i].x() / kR, p[i].y() / kR).transpose();
    b(static_cast<Eigen::Index>(i)) = d[i];
  }
  const Eigen::VectorXd c = (a.transpose() * a).ldlt().solve(a.transpose() * b);
  double worst = 0;
  for (int j = 0; j < 15; ++j) worst = std::max(worst, std::abs(c(j) - fit.Coefficient(j)));
  EXPECT_LT(worst, 1e-10);
  std::printf("deviations.csv (%zu points): largest |c_j(QR) - c_j(normal equations)| = %.2e um\n",
              p.size(), worst);
  // The known form: c5 = 1.5 / sqrt(6) within the noise.
  EXPECT_NEAR(fit.Coefficient(5), 1.5 / std::sqrt(6), 0.02);

  // Independent 2 at order 8: the 45 monomials x^a y^b (a + b <= 8) span the same space, so the
  // fitted series must agree point by point.
  const ZernikeFit fit8 = FitZernike(p, d, {.order = 8, .radius_mm = kR});
  Eigen::MatrixXd m(static_cast<Eigen::Index>(p.size()), 45);
  for (size_t i = 0; i < p.size(); ++i) {
    int k = 0;
    for (int deg = 0; deg <= 8; ++deg)
      for (int ax = 0; ax <= deg; ++ax)
        m(static_cast<Eigen::Index>(i), k++) =
            std::pow(p[i].x() / kR, ax) * std::pow(p[i].y() / kR, deg - ax);
  }
  const Eigen::VectorXd mc = (m.transpose() * m).ldlt().solve(m.transpose() * b);
  const Eigen::VectorXd series = m * mc;
  double worst_value = 0;
  for (size_t i = 0; i < p.size(); ++i)
    worst_value = std::max(worst_value, std::abs(series(static_cast<Eigen::Index>(i)) -
                                                 fit8.Evaluate(p[i].x(), p[i].y())));
  EXPECT_LT(worst_value, 1e-6);
  std::printf("order 8: largest |series(QR) - series(monomial normal equations)| = %.2e um\n",
              worst_value);
}

}  // namespace
}  // namespace lensqc
