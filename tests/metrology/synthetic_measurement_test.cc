#include "metrology/synthetic_measurement.h"

#include <gtest/gtest.h>

#include <numeric>

#include "common/analytic_surfaces.h"
#include "core/errors.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"
#include "test_util.h"

namespace lensqc::metrology {
namespace {

const testing::ToricSurface& Toric() {
  static const testing::ToricSurface toric(80.0, 100.0, 40.0);
  return toric;
}

Rigid3d SomePose() {
  return Rigid3d::FromAxisAngle(Vec3(1, -2, 0.5).normalized(), 0.3, Vec3(12.5, -40.0, 250.0));
}

TEST(SyntheticMeasurement, TruthTransformRecoversTheDesignPoints) {
  MeasurementSpec spec;
  spec.probe_radius_mm = 1.5;
  spec.measurement_from_design = SomePose();
  const SyntheticMeasurement m = GenerateMeasurement(Toric(), spec);
  EXPECT_TRUE(testing::PosesNear(m.design_from_measurement * spec.measurement_from_design,
                                 Rigid3d(), 1e-9, 1e-9));
  // 1 mm raster inside a 60 mm aperture: pi * 30^2 points, give or take the rim.
  EXPECT_NEAR(static_cast<double>(m.centres.size()), M_PI * 900.0, 60.0);
  EXPECT_EQ(m.skipped_outside_design, 0u);
  for (size_t i = 0; i < m.centres.size(); ++i) {
    const Vec3 centre_in_design = m.design_from_measurement * m.centres.points[i];
    const Vec3 surface = centre_in_design - spec.probe_radius_mm * m.design_normals[i];
    ASSERT_LT((surface - m.design_points[i]).norm(), 1e-9);
    // On the design, at the pattern position, with the design normal.
    const FootPoint foot = Toric().Project(m.design_points[i]);
    ASSERT_LT(std::abs(foot.signed_distance_mm), 1e-9);
    ASSERT_LT((foot.normal - m.design_normals[i]).norm(), 1e-9);
    const Vec2 xy = m.design_points[i].head<2>();
    ASSERT_LE(xy.norm(), 30.0 + 1e-9);
    ASSERT_NEAR(xy.x(), std::round(xy.x()), 1e-9);
    ASSERT_NEAR(xy.y(), std::round(xy.y()), 1e-9);
    ASSERT_EQ(m.true_deviation_um[i], 0.0);
  }
  EXPECT_EQ(m.centres.source_lines.back(), static_cast<long>(m.centres.size()));
}

TEST(SyntheticMeasurement, SpiralSpacing) {
  MeasurementSpec spec;
  spec.pattern = ScanPattern::kSpiral;
  spec.spiral_spacing_mm = 0.7;
  const SyntheticMeasurement m = GenerateMeasurement(Toric(), spec);
  std::vector<Vec3> xy0;
  for (const Vec3& p : m.design_points) xy0.emplace_back(p.x(), p.y(), 0.0);
  const NeighborIndex index(xy0);
  std::vector<double> nn;
  for (size_t i = 0; i < xy0.size(); ++i) {
    std::vector<double> d2;
    index.Nearest(xy0[i], 2, &d2);
    nn.push_back(std::sqrt(d2[1]));
  }
  std::sort(nn.begin(), nn.end());
  EXPECT_NEAR(nn[nn.size() / 2], 0.7, 0.05);
  EXPECT_NEAR(static_cast<double>(m.centres.size()), M_PI * 900.0 / (0.7 * 0.7),
              0.03 * M_PI * 900.0 / 0.49);
}

TEST(SyntheticMeasurement, NoiseStatisticsAlongTheNormal) {
  MeasurementSpec spec;
  spec.noise_sigma_um = 0.5;
  spec.seed = 11;
  spec.measurement_from_design = SomePose();
  const SyntheticMeasurement m = GenerateMeasurement(Toric(), spec);
  const size_t n = m.centres.size();
  double sum = 0, sum2 = 0;
  for (size_t i = 0; i < n; ++i) {
    // The noise is what the ball centre deviates along the normal, in um.
    const Vec3 c = m.design_from_measurement * m.centres.points[i];
    const double along_um =
        ((c - m.design_points[i]).dot(m.design_normals[i]) - spec.probe_radius_mm) * 1e3;
    ASSERT_NEAR(along_um, m.noise_um[i], 1e-6);
    ASSERT_LT(((c - m.design_points[i]) -
               (c - m.design_points[i]).dot(m.design_normals[i]) * m.design_normals[i])
                  .norm(),
              1e-9);
    sum += m.noise_um[i];
    sum2 += m.noise_um[i] * m.noise_um[i];
  }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_LT(std::abs(mean), 4 * 0.5 / std::sqrt(n));
  EXPECT_NEAR(sd, 0.5, 0.5 * 4 / std::sqrt(2.0 * n));
  // Same seed, same draws; another seed, other draws.
  const SyntheticMeasurement again = GenerateMeasurement(Toric(), spec);
  EXPECT_EQ(again.noise_um, m.noise_um);
  spec.seed = 12;
  EXPECT_NE(GenerateMeasurement(Toric(), spec).noise_um, m.noise_um);
}

TEST(SyntheticMeasurement, DefectsAndOutliersWhereRequested) {
  MeasurementSpec spec;
  spec.bump_amplitude_um = 2.0;
  spec.bump_centre_mm = Vec2(10, -5);
  spec.bump_sigma_mm = 3.0;
  spec.astig_amplitude_um = 1.0;
  spec.astig_axis_deg = 30.0;
  spec.outlier_count = 7;
  spec.outlier_magnitude_um = 40.0;
  const SyntheticMeasurement m = GenerateMeasurement(Toric(), spec);
  const double axis = 30.0 * M_PI / 180.0;
  size_t outliers = 0;
  for (size_t i = 0; i < m.centres.size(); ++i) {
    const Vec2 xy = m.design_points[i].head<2>();
    const double r = xy.norm(), theta = std::atan2(xy.y(), xy.x());
    const double bump = 2.0 * std::exp(-(xy - Vec2(10, -5)).squaredNorm() / 18.0);
    const double astig = r * r / 900.0 * std::cos(2 * (theta - axis));
    ASSERT_NEAR(m.defect_um[i], bump + astig, 1e-12);
    if (m.is_outlier[i]) {
      ++outliers;
      EXPECT_NEAR(std::abs(m.true_deviation_um[i] - m.defect_um[i]), 40.0, 1e-12);
    } else {
      EXPECT_EQ(m.true_deviation_um[i], m.defect_um[i]);
    }
    if ((xy - Vec2(10, -5)).norm() < 1e-9) {
      EXPECT_NEAR(m.defect_um[i] - astig, 2.0, 1e-12);
    }
  }
  EXPECT_EQ(outliers, 7u);
}

TEST(SyntheticMeasurement, SpecIsValidated) {
  MeasurementSpec spec;
  spec.raster_step_mm = 0;
  EXPECT_THROW(spec.Validate(), InvalidInputError);
  spec = {};
  spec.raster_step_mm = 0.001;  // 2.8e9 points
  EXPECT_THROW(spec.Validate(), InvalidInputError);
  spec = {};
  spec.probe_radius_mm = -1;
  EXPECT_THROW(spec.Validate(), InvalidInputError);
  spec = {};
  spec.noise_sigma_um = std::nan("");
  EXPECT_THROW(spec.Validate(), InvalidInputError);
  spec = {};
  spec.bump_amplitude_um = 1;
  spec.bump_sigma_mm = 0;
  EXPECT_THROW(spec.Validate(), InvalidInputError);
  spec = {};
  spec.outlier_count = -2;
  EXPECT_THROW(spec.Validate(), InvalidInputError);
  spec = {};
  spec.aperture_diameter_mm = 0;
  EXPECT_THROW(GenerateMeasurement(Toric(), spec), InvalidInputError);
  // An aperture larger than the blank: positions off the design are skipped and counted.
  spec = {};
  spec.aperture_diameter_mm = 90.0;
  const SyntheticMeasurement m = GenerateMeasurement(Toric(), spec);
  EXPECT_GT(m.skipped_outside_design, 0u);
  for (const Vec3& p : m.design_points) EXPECT_LE(p.head<2>().norm(), 40.0 + 1e-9);
}

}  // namespace
}  // namespace lensqc::metrology
