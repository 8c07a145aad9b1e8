// The generator's correction surface against known answers: a sphere design with a known
// astigmatic form error measured (synthetic), its Zernike fit, the correction grid written as a
// DCS file and read back as a design.
#include "qc/check/correction.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/errors.h"
#include "core/sag_grid.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

constexpr double kAstigUm = 4.0, kAxisDeg = 30.0, kRadius = 30.0;

// The known defect of the synthetic measurement (metrology/synthetic_measurement.h).
double Defect(double x, double y) {
  const double r = std::hypot(x, y), t = std::atan2(y, x);
  return kAstigUm * r * r / (kRadius * kRadius) * std::cos(2 * (t - kAxisDeg * M_PI / 180));
}

struct Lens {
  nurbs::SampleDesignSpec spec;
  std::shared_ptr<const ExactSurface> design;
  metrology::SyntheticMeasurement measured;
  ZernikeFit fit;
};

Lens MakeLens() {
  Lens l;
  l.design = nurbs::MakeSampleDesign(l.spec);  // sphere R 88.33 mm, 70 mm blank
  metrology::MeasurementSpec m;
  m.aperture_diameter_mm = 2 * kRadius;
  m.probe_radius_mm = 0.0;
  m.noise_sigma_um = 0.2;
  m.astig_amplitude_um = kAstigUm;
  m.astig_axis_deg = kAxisDeg;
  m.seed = 15;
  l.measured = metrology::GenerateMeasurement(*l.design, m);
  std::vector<Vec2> xy;
  for (const Vec3& p : l.measured.design_points) xy.push_back(p.head<2>());
  l.fit = FitZernike(xy, l.measured.true_deviation_um, {.order = 8, .radius_mm = kRadius});
  return l;
}

TEST(Correction, GridIsDesignMinusTheFittedDeviationAlongZ) {
  const Lens l = MakeLens();
  const CorrectionGrid c =
      MakeCorrectionGrid(*l.design, l.fit, {.grid_step_mm = 0.5, .blank_diameter_mm = 70});
  const SagGrid& g = c.grid;
  EXPECT_EQ(g.columns, 141);
  EXPECT_EQ(g.rows, 141);
  EXPECT_EQ(c.off_design_nodes, 0u);
  EXPECT_EQ(c.known_nodes + c.outside_radius_nodes, 141u * 141u);
  EXPECT_NEAR(c.max_abs_correction_um, kAstigUm / std::sqrt(1 - std::pow(kRadius / 88.33, 2)), 0.1);
  const double rs = l.spec.radius_mm;
  double worst = 0;
  for (int r = 0; r < g.rows; ++r)
    for (int col = 0; col < g.columns; ++col) {
      const double x = g.X(col), y = g.Y(r);
      if (std::hypot(x, y) > kRadius) {
        EXPECT_TRUE(std::isnan(g.At(col, r)));
        continue;
      }
      const double nz = std::sqrt(rs * rs - x * x - y * y) / rs;
      const double expected = nurbs::SampleDesignZ(l.spec, x, y) - l.fit.Evaluate(x, y) * 1e-3 / nz;
      worst = std::max(worst, std::abs(g.At(col, r) - expected));
    }
  EXPECT_LT(worst, 1e-9);  // the design z found by Newton's method equals the sphere's formula
}

TEST(Correction, WrittenAndReadBackAsDesignReproducesTheCorrectedSag) {
  const Lens l = MakeLens();
  const CorrectionGrid c =
      MakeCorrectionGrid(*l.design, l.fit, {.grid_step_mm = 0.5, .blank_diameter_mm = 70});
  const auto path = testing::ScratchDir() / "correction.sdf";
  WriteSagGrid(c.grid, path);
  const nurbs::Design back = nurbs::ReadDesign(path);
  EXPECT_EQ(back.format, "SDF");
  const UvBox box = back.surface->Domain();
  // The known nodes form a disk of radius 30 mm: the largest known rectangle is about its
  // inscribed square (42 mm wide).
  EXPECT_GT(box.max.x() - box.min.x(), 40.0);
  EXPECT_LE(std::hypot(box.max.x(), box.max.y()), kRadius + 1e-9);

  // 1. The corrected sag between nodes: the read-back surface against the analytic design minus
  // the fitted deviation along z. Bound: printed precision (0.5 nm) + interpolation error.
  const double rs = l.spec.radius_mm;
  std::mt19937_64 rng = testing::Rng(3);
  std::uniform_real_distribution<double> ux(box.min.x(), box.max.x()), uy(box.min.y(), box.max.y());
  double sag_err = 0;
  for (int k = 0; k < 5000; ++k) {
    const double x = ux(rng), y = uy(rng);
    const SurfacePoint p = back.surface->Evaluate(Vec2(x, y));
    const double nz = std::sqrt(rs * rs - x * x - y * y) / rs;
    const double expected = nurbs::SampleDesignZ(l.spec, x, y) - l.fit.Evaluate(x, y) * 1e-3 / nz;
    sag_err = std::max(sag_err, std::abs(p.position.z() - expected));
  }
  EXPECT_LT(sag_err, 1e-6);

  // 2. The correction surface checked against the design shows the negated deviation: its points'
  // signed distances from the design are -(fitted deviation), and -(true defect) within the fit's
  // noise.
  double vs_fit = 0, vs_truth = 0;
  for (int k = 0; k < 2000; ++k) {
    const double x = ux(rng), y = uy(rng);
    const Vec3 q = back.surface->Evaluate(Vec2(x, y)).position;
    const FootPoint f = l.design->Project(q);
    ASSERT_TRUE(f.converged);
    const double d_um = f.signed_distance_mm * 1e3;
    vs_fit = std::max(vs_fit, std::abs(d_um + l.fit.Evaluate(f.position.x(), f.position.y())));
    vs_truth = std::max(vs_truth, std::abs(d_um + Defect(f.position.x(), f.position.y())));
  }
  EXPECT_LT(vs_fit, 0.002);
  EXPECT_LT(vs_truth, 0.1);

  // 3. The measured points (design + defect + 0.2 um noise) checked against the correction
  // surface: the error plus the correction, twice the deviation.
  double vs_twice = 0;
  size_t used = 0;
  for (size_t i = 0; i < l.measured.centres.points.size(); ++i) {
    const Vec3& p = l.measured.centres.points[i];
    if (!box.Contains(p.head<2>(), -0.5)) continue;
    const FootPoint f = back.surface->Project(p);
    ASSERT_TRUE(f.converged);
    vs_twice = std::max(vs_twice,
                        std::abs(f.signed_distance_mm * 1e3 -
                                 (l.measured.true_deviation_um[i] + l.fit.Evaluate(p.x(), p.y()))));
    ++used;
  }
  EXPECT_GT(used, 1500u);
  EXPECT_LT(vs_twice, 0.01);

  // 4. Closing the loop: a lens cut to the correction surface by a process that repeats the same
  // form error measures as the design, within the fit's noise.
  metrology::MeasurementSpec m;
  m.aperture_diameter_mm = 40.0;
  m.probe_radius_mm = 0.0;
  m.astig_amplitude_um = kAstigUm * std::pow(20.0 / kRadius, 2);  // the same defect at r_max 20 mm
  m.astig_axis_deg = kAxisDeg;
  const metrology::SyntheticMeasurement recut = metrology::GenerateMeasurement(*back.surface, m);
  double loop = 0;
  for (const Vec3& p : recut.centres.points) {
    const FootPoint f = l.design->Project(p);
    loop = std::max(loop, std::abs(f.signed_distance_mm * 1e3));
  }
  std::printf(
      "correction grid 141 x 141 at 0.5 mm, %zu known nodes: corrected sag error %.2e mm; "
      "correction vs design + fitted deviation max %.4f um, + true defect max %.4f um; "
      "measured vs correction - 2 d max %.4f um; recut lens vs design max %.4f um (defect "
      "%.1f um)\n",
      c.known_nodes, sag_err, vs_fit, vs_truth, vs_twice, loop, kAstigUm);
  EXPECT_LT(loop, 0.1);
}

// Half a lens measured (y > 0): the series' radius is the whole lens's, but the nodes no measured
// point is near stay unknown (issue 27: the half nobody measured was extrapolated).
TEST(Correction, NodesOutsideTheMeasuredAreaAreUnknown) {
  const Lens l = MakeLens();
  MeasuredArea half;
  half.radius_mm = 1.0;
  for (const Vec3& p : l.measured.design_points)
    if (p.y() > 0) half.points_mm.push_back(p.head<2>());
  const CorrectionOptions o{.grid_step_mm = 0.5, .blank_diameter_mm = 70};
  const CorrectionGrid whole = MakeCorrectionGrid(*l.design, l.fit, o);
  const CorrectionGrid c = MakeCorrectionGrid(*l.design, l.fit, o, &half);
  EXPECT_EQ(c.known_nodes + c.outside_radius_nodes + c.unmeasured_nodes, 141u * 141u);
  EXPECT_EQ(c.outside_radius_nodes, whole.outside_radius_nodes);
  // About half the disk's nodes, plus the seam within the coverage radius of the points.
  EXPECT_GT(c.known_nodes, whole.known_nodes * 0.45);
  EXPECT_LT(c.known_nodes, whole.known_nodes * 0.56);
  for (int r = 0; r < c.grid.rows; ++r)
    for (int col = 0; col < c.grid.columns; ++col) {
      const double y = c.grid.Y(r);
      if (y < -1.0) {
        EXPECT_TRUE(std::isnan(c.grid.At(col, r))) << c.grid.X(col) << ", " << y;
      }
      if (std::isfinite(c.grid.At(col, r))) {
        EXPECT_NEAR(c.grid.At(col, r), whole.grid.At(col, r), 1e-9);  // Newton from other seeds
      }
    }
  MeasuredArea none;
  EXPECT_THROW(MakeCorrectionGrid(*l.design, l.fit, o, &none), InvalidInputError);
}

TEST(Correction, OptionsAreValidated) {
  const Lens l = MakeLens();
  EXPECT_THROW(MakeCorrectionGrid(*l.design, l.fit, {.grid_step_mm = 0.0}), InvalidInputError);
  EXPECT_THROW(MakeCorrectionGrid(*l.design, l.fit, {.blank_diameter_mm = -1}), InvalidInputError);
  EXPECT_THROW(MakeCorrectionGrid(*l.design, ZernikeFit{}, {}), InvalidInputError);
  // Blank 0: the largest centred square inside the design's bounds.
  const CorrectionGrid c = MakeCorrectionGrid(*l.design, l.fit, {.grid_step_mm = 1.0});
  EXPECT_GE(c.grid.width_mm, 70.0);
}

}  // namespace
}  // namespace lensqc::qc
