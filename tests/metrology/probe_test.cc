#include "metrology/probe.h"

#include <gtest/gtest.h>

#include "common/analytic_surfaces.h"
#include "core/errors.h"
#include "metrology/jet_curvature.h"
#include "metrology/synthetic_measurement.h"
#include "test_util.h"

namespace lensqc::metrology {
namespace {

constexpr double kSphereR = 88.33, kBallR = 1.0;

SyntheticMeasurement SphereRaster() {
  static const testing::SphereSurface sphere(kSphereR, 40.0);
  MeasurementSpec spec;
  spec.raster_step_mm = 1.0;
  spec.aperture_diameter_mm = 60.0;
  spec.probe_radius_mm = kBallR;
  return GenerateMeasurement(sphere, spec);
}

double SphereDistance(const Vec3& p) {
  return std::abs((p - Vec3(0, 0, -kSphereR)).norm() - kSphereR);
}

TEST(Probe, DesignNormalsCompensateOntoTheSurface) {
  const SyntheticMeasurement m = SphereRaster();
  for (const Vec3& c : m.centres.points) ASSERT_NEAR(SphereDistance(c), kBallR, 1e-9);
  const PointSet surface = CompensateProbe(m.centres, kBallR, m.design_normals);
  double worst = 0;
  for (const Vec3& p : surface.points) worst = std::max(worst, SphereDistance(p));
  EXPECT_LT(worst, 1e-9);
  EXPECT_EQ(surface.source_lines, m.centres.source_lines);
  EXPECT_EQ(surface.normals.size(), surface.size());
}

TEST(Probe, EstimatedNormalsCompensateWithinAFewNanometres) {
  const SyntheticMeasurement m = SphereRaster();
  const std::vector<Vec3> normals = EstimateNormals(m.centres.points, 25, Vec3::UnitZ());
  const PointSet surface = CompensateProbe(m.centres, kBallR, normals);
  double worst_inner = 0, worst = 0, worst_angle = 0;
  for (size_t i = 0; i < surface.size(); ++i) {
    EXPECT_GT(normals[i].z(), 0.0);
    const double d = SphereDistance(surface.points[i]);
    worst = std::max(worst, d);
    if (m.centres.points[i].head<2>().norm() <= 27.0) {
      worst_inner = std::max(worst_inner, d);
      worst_angle =
          std::max(worst_angle, std::acos(std::min(1.0, normals[i].dot(m.design_normals[i]))));
    }
  }
  // Inside, a symmetric neighbourhood gives the radial direction almost exactly; on the rim the
  // one-sided patch tilts the PCA normal (the error in the surface distance is R_ball * angle^2 /
  // 2).
  EXPECT_LT(worst_inner, 3e-6) << "max angle " << worst_angle;
  EXPECT_LT(worst, 2e-4);
  std::printf("[ figures  ] PCA-normal compensation: %.2e mm inner 90 %%, %.2e mm overall\n",
              worst_inner, worst);
  // Jet normals (degree 2) are accurate on the rim as well.
  std::vector<Vec3> jet_normals;
  JetCurvature(m.centres.points, {}, &jet_normals);
  const PointSet jet_surface = CompensateProbe(m.centres, kBallR, jet_normals);
  double worst_jet = 0;
  for (const Vec3& p : jet_surface.points) worst_jet = std::max(worst_jet, SphereDistance(p));
  EXPECT_LT(worst_jet, 1e-6);
  std::printf("[ figures  ] jet-normal compensation: %.2e mm overall\n", worst_jet);
}

TEST(Probe, CompensateWithJetNormalsLandsOnTheSphere) {
  const SyntheticMeasurement m = SphereRaster();
  const PointSet surface = CompensateProbeWithJetNormals(m.centres, kBallR, JetOptions{});
  ASSERT_EQ(surface.size(), m.centres.size());
  double worst = 0;
  for (const Vec3& p : surface.points) worst = std::max(worst, SphereDistance(p));
  EXPECT_LT(worst, 1e-6);
  EXPECT_EQ(surface.source_lines, m.centres.source_lines);
  EXPECT_EQ(surface.normals.size(), surface.size());
  // Radius 0: the centres come back as they are, without a fit.
  const PointSet same = CompensateProbeWithJetNormals(m.centres, 0.0, JetOptions{});
  EXPECT_EQ(same.points, m.centres.points);
  EXPECT_THROW(CompensateProbeWithJetNormals(m.centres, -1.0, JetOptions{}), InvalidInputError);
}

TEST(Probe, NormalsFollowTheTowardsDirection) {
  const SyntheticMeasurement m = SphereRaster();
  const std::vector<Vec3> down = EstimateNormals(m.centres.points, 12, Vec3(0, 0, -3));
  for (const Vec3& n : down) EXPECT_LT(n.z(), 0.0);
}

TEST(Probe, InvalidInputs) {
  const SyntheticMeasurement m = SphereRaster();
  EXPECT_THROW(CompensateProbe(m.centres, -1.0, m.design_normals), InvalidInputError);
  EXPECT_THROW(CompensateProbe(m.centres, std::nan(""), m.design_normals), InvalidInputError);
  std::vector<Vec3> fewer(m.design_normals.begin(), m.design_normals.end() - 1);
  EXPECT_THROW(CompensateProbe(m.centres, 1.0, fewer), InvalidInputError);
  std::vector<Vec3> zero = m.design_normals;
  zero[5] = Vec3::Zero();
  EXPECT_THROW(CompensateProbe(m.centres, 1.0, zero), InvalidInputError);
  EXPECT_NO_THROW(CompensateProbe(m.centres, 0.0, m.design_normals));
  EXPECT_THROW(EstimateNormals(m.centres.points, 2, Vec3::UnitZ()), InvalidInputError);
  EXPECT_THROW(EstimateNormals({Vec3::Zero(), Vec3::UnitX(), Vec3::UnitY()}, 4, Vec3::UnitZ()),
               InvalidInputError);
  EXPECT_THROW(EstimateNormals(m.centres.points, 8, Vec3::Zero()), InvalidInputError);
  std::vector<Vec3> line;
  for (int i = 0; i < 10; ++i) line.emplace_back(i, 2 * i, 0);
  EXPECT_THROW(EstimateNormals(line, 5, Vec3::UnitZ()), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::metrology
