#include "metrology/jet_curvature.h"

#include <gtest/gtest.h>

#include "common/analytic_surfaces.h"
#include "core/errors.h"
#include "core/power.h"
#include "metrology/probe.h"
#include "metrology/synthetic_measurement.h"
#include "test_util.h"

namespace lensqc::metrology {
namespace {

constexpr double kIndex = 1.53;

// A noise-free 1 mm raster of probe ball centres (R_ball = 1 mm) over a 60 mm aperture, compensated
// along the jet normals of the ball centres (the ball-centre surface is an offset of the lens
// surface: same normals). PCA normals would do inside, but on the rim their one-sided patches
// tilt them and the 0.2 um they misplace rim points shows as 0.02 D a few mm inside.
struct Surfaced {
  SyntheticMeasurement m;
  std::vector<Vec3> surface_points;  // measurement frame
};

Surfaced Measure(const ExactSurface& design, const Rigid3d& measurement_from_design) {
  MeasurementSpec spec;
  spec.raster_step_mm = 1.0;
  spec.aperture_diameter_mm = 60.0;
  spec.probe_radius_mm = 1.0;
  spec.measurement_from_design = measurement_from_design;
  Surfaced s{GenerateMeasurement(design, spec), {}};
  const Vec3 up = measurement_from_design.rotation * Vec3::UnitZ();
  JetOptions options;
  options.towards = up;
  std::vector<Vec3> normals;
  JetCurvature(s.m.centres.points, options, &normals);
  s.surface_points = CompensateProbe(s.m.centres, spec.probe_radius_mm, normals).points;
  return s;
}

double AxisDifferenceDeg(double a, double b) {
  const double d = std::fmod(std::abs(a - b), 180.0);
  return std::min(d, 180.0 - d);
}

TEST(JetCurvature, SphereGivesSixDioptresAndNoCylinder) {
  const double radius = 88.33;  // (1.53 - 1) / 88.33 mm = 6.0002 D
  const testing::SphereSurface sphere(radius, 40.0);
  // A tilted, shifted part on the machine: curvature must not care.
  const Rigid3d pose = Rigid3d::FromAxisAngle(Vec3(0.3, -1, 0).normalized(), 0.05, Vec3(2, -1, 30));
  const Surfaced s = Measure(sphere, pose);
  JetOptions options;
  options.towards = pose.rotation * Vec3::UnitZ();
  std::vector<Vec3> normals;
  const std::vector<SurfaceCurvature> k = JetCurvature(s.surface_points, options, &normals);
  const double expected = (kIndex - 1) * 1000.0 / radius;
  double worst_sphere = 0, worst_cyl = 0, worst_normal = 0;
  size_t inner = 0;
  for (size_t i = 0; i < k.size(); ++i) {
    EXPECT_GE(k[i].k1, k[i].k2);
    if (s.m.design_points[i].head<2>().norm() > 0.9 * 30.0) continue;
    ++inner;
    const SurfacePower p = PowerFromCurvature(k[i], kIndex);
    worst_sphere = std::max(worst_sphere, std::abs(p.mean_sphere_dpt - expected));
    worst_cyl = std::max(worst_cyl, p.cylinder_dpt);
    worst_normal =
        std::max(worst_normal, (normals[i] - pose.rotation * s.m.design_normals[i]).norm());
  }
  EXPECT_GT(inner, 2000u);
  EXPECT_LT(worst_sphere, 0.01);
  EXPECT_LT(worst_cyl, 0.01);
  EXPECT_LT(worst_normal, 1e-4);
  std::printf("[ figures  ] sphere 6 D: max |mean sphere error| %.2e D, max cylinder %.2e D\n",
              worst_sphere, worst_cyl);
}

TEST(JetCurvature, ToricGivesCylinderAndAxis90) {
  const testing::ToricSurface toric(80.0, 100.0, 40.0);
  const Surfaced s = Measure(toric, Rigid3d());
  const std::vector<SurfaceCurvature> k = JetCurvature(s.surface_points);
  const double apex_cyl = (kIndex - 1) * (1.0 / 80 - 1.0 / 100) * 1000.0;  // 1.325 D
  double worst_cyl = 0, worst_sphere = 0, worst_axis = 0, worst_apex_axis = 0;
  for (size_t i = 0; i < k.size(); ++i) {
    if (s.m.design_points[i].head<2>().norm() > 0.9 * 30.0) continue;
    const SurfacePower p = PowerFromCurvature(k[i], kIndex);
    const SurfacePower exact = PowerFromCurvature(toric.Curvature(s.m.design_uv[i]), kIndex);
    worst_cyl = std::max(worst_cyl, std::abs(p.cylinder_dpt - exact.cylinder_dpt));
    worst_sphere = std::max(worst_sphere, std::abs(p.mean_sphere_dpt - exact.mean_sphere_dpt));
    worst_axis = std::max(worst_axis, AxisDifferenceDeg(p.axis_deg, exact.axis_deg));
    worst_apex_axis = std::max(worst_apex_axis, AxisDifferenceDeg(p.axis_deg, 90.0));
    if (s.m.design_points[i].head<2>().norm() < 0.5) {
      EXPECT_NEAR(p.cylinder_dpt, apex_cyl, 0.005);
      EXPECT_NEAR(p.axis_deg, 90.0, 0.1);
      EXPECT_NEAR(exact.cylinder_dpt, apex_cyl, 1e-9);
    }
  }
  EXPECT_LT(worst_cyl, 0.01);
  EXPECT_LT(worst_sphere, 0.01);
  EXPECT_LT(worst_axis, 0.5);
  EXPECT_LT(worst_apex_axis, 5.0);  // the torus's principal directions turn a little off-axis
  std::printf("[ figures  ] toric: max error cylinder %.2e D, sphere %.2e D, axis %.3f deg\n",
              worst_cyl, worst_sphere, worst_axis);
}

TEST(JetCurvature, SignFollowsTowardsAndIsDeterministic) {
  const testing::SphereSurface sphere(50.0, 20.0);
  MeasurementSpec spec;
  spec.aperture_diameter_mm = 30.0;
  spec.probe_radius_mm = 0.0;
  const SyntheticMeasurement m = GenerateMeasurement(sphere, spec);
  JetOptions options;
  options.fitting_degree = 3;
  options.k = 30;
  options.threads = 1;
  const std::vector<SurfaceCurvature> up = JetCurvature(m.centres.points, options);
  options.threads = 2;
  const std::vector<SurfaceCurvature> up2 = JetCurvature(m.centres.points, options);
  options.towards = -Vec3::UnitZ();
  const std::vector<SurfaceCurvature> down = JetCurvature(m.centres.points, options);
  for (size_t i = 0; i < up.size(); ++i) {
    if (m.design_points[i].head<2>().norm() <= 12.0) {
      EXPECT_NEAR(up[i].mean, 1.0 / 50.0, 5e-5);  // convex seen from +z
    }
    EXPECT_EQ(up[i].k1, up2[i].k1);
    EXPECT_EQ(up[i].k2, up2[i].k2);
    EXPECT_NEAR(down[i].mean, -up[i].mean, 1e-12);  // concave seen from -z
    EXPECT_NEAR(down[i].k1, -up[i].k2, 1e-12);
  }
}

TEST(JetCurvature, OptionsAreValidated) {
  JetOptions options;
  options.k = 5;  // a quadric has 6 coefficients
  EXPECT_THROW(options.Validate(), InvalidInputError);
  options = {};
  options.fitting_degree = 4;
  options.k = 14;  // needs 15
  EXPECT_THROW(options.Validate(), InvalidInputError);
  options = {};
  options.monge_degree = 3;  // above the fitting degree
  EXPECT_THROW(options.Validate(), InvalidInputError);
  options = {};
  options.towards = Vec3::Zero();
  EXPECT_THROW(options.Validate(), InvalidInputError);
  std::vector<Vec3> few(10, Vec3::Zero());
  EXPECT_THROW(JetCurvature(few), InvalidInputError);  // fewer than k = 25
}

TEST(JetCurvature, RadiusNeighbourhoodAndSubsetAgreeWithTheFullFit) {
  const testing::SphereSurface sphere(88.33, 40.0);
  const Surfaced s = Measure(sphere, Rigid3d());
  JetOptions options;
  const std::vector<SurfaceCurvature> all = JetCurvature(s.surface_points, options);
  const std::vector<uint32_t> at = {0, 17, 400, 1234};
  const std::vector<SurfaceCurvature> some = JetCurvatureAt(s.surface_points, at, options);
  ASSERT_EQ(some.size(), at.size());
  for (size_t a = 0; a < at.size(); ++a) EXPECT_EQ(some[a].k1, all[at[a]].k1);
  // A 3 mm radius holds about 28 points of a 1 mm raster: more than k, the same sphere.
  options.radius_mm = 3.0;
  options.max_points = 60;
  const std::vector<SurfaceCurvature> wide = JetCurvatureAt(s.surface_points, {1234}, options);
  EXPECT_NEAR(PowerFromCurvature(wide[0], kIndex).mean_sphere_dpt, 6.0, 0.01);
  EXPECT_THROW(JetCurvatureAt(s.surface_points, {100000}, options), InvalidInputError);
  options.max_points = 10;  // fewer than k
  EXPECT_THROW(JetCurvatureAt(s.surface_points, {0}, options), InvalidInputError);
}

// Paired jets fit the second set over the first set's neighbourhoods: the same set twice gives
// JetCurvatureAt's results exactly, and a shifted copy the same curvatures.
TEST(JetCurvature, PairedJetsShareTheNeighbourhoods) {
  const testing::SphereSurface sphere(88.33, 40.0);
  const Surfaced s = Measure(sphere, Rigid3d());
  JetOptions options;
  options.radius_mm = 3.0;
  options.max_points = 60;
  const std::vector<uint32_t> at = {0, 17, 400, 1234};
  const std::vector<SurfaceCurvature> single = JetCurvatureAt(s.surface_points, at, options);
  std::vector<Vec3> shifted = s.surface_points;
  for (Vec3& p : shifted) p += Vec3(0.1, -0.2, 0.3);
  const PairedJets same = JetCurvatureAtPaired(s.surface_points, s.surface_points, at, options);
  const PairedJets moved = JetCurvatureAtPaired(s.surface_points, shifted, at, options);
  ASSERT_EQ(same.first.size(), at.size());
  ASSERT_EQ(moved.second.size(), at.size());
  for (size_t a = 0; a < at.size(); ++a) {
    EXPECT_EQ(same.first[a].k1, single[a].k1);
    EXPECT_EQ(same.second[a].k2, single[a].k2);
    EXPECT_NEAR(moved.second[a].k1, single[a].k1, 1e-9);
    EXPECT_NEAR(moved.second[a].k2, single[a].k2, 1e-9);
  }
  shifted.pop_back();
  EXPECT_THROW(JetCurvatureAtPaired(s.surface_points, shifted, at, options), InvalidInputError);
}

// The fit's physical size is the radius, whatever the density: on z = c x^4 (curvature 12 c x^2,
// zero at the origin) a quadric over radius r sees a curvature of order c r^2 at x = 0. With a
// 0.25 mm and a 0.1 mm raster (about 310 and 1960 points within 2.5 mm, both beyond the 150-point
// cap) the answers agree; had the cap shrunk the patch to the 150 nearest points (radius 0.7 mm
// on the fine raster) the fine raster's answer would be about 12 times smaller.
TEST(JetCurvature, RadiusFitDoesNotShrinkWithDensity) {
  const double c = 1e-2;
  auto raster = [c](double step) {
    std::vector<Vec3> p;
    const int n = static_cast<int>(std::round(4.0 / step));
    for (int i = -n; i <= n; ++i)
      for (int j = -n; j <= n; ++j) {
        const double x = i * step, y = j * step;
        p.emplace_back(x, y, c * x * x * x * x);
      }
    return p;
  };
  JetOptions options;
  options.radius_mm = 2.5;
  options.max_points = 150;
  auto centre_curvature = [&](const std::vector<Vec3>& p) {
    size_t centre = 0;
    for (size_t i = 0; i < p.size(); ++i)
      if (p[i].head<2>().norm() < p[centre].head<2>().norm()) centre = i;
    return JetCurvatureAt(p, {static_cast<uint32_t>(centre)}, options)[0];
  };
  const SurfaceCurvature coarse = centre_curvature(raster(0.25));
  const SurfaceCurvature fine = centre_curvature(raster(0.1));
  // Opening towards +z is concave seen from +z: negative.
  ASSERT_LT(coarse.k2, -1e-3) << coarse.k1 << " " << coarse.k2;
  EXPECT_NEAR(fine.k2 / coarse.k2, 1.0, 0.05) << coarse.k2 << " " << fine.k2;
}

// A scanner's density (a 0.04 mm raster: some 12 000 points within a 2.5 mm radius, 80 times
// the 150-point cap) draws the radius neighbourhoods from one point per cube. The fit of a
// sphere is what a 0.2 mm raster's (490 points within the radius, not thinned) is at the same
// places: the jet's own bias (a quadric over 2.5 mm of a sphere's quartic sag, 1e-3 D), not a
// change of the thinning.
TEST(JetCurvature, ADenseRadiusNeighbourhoodIsThinnedToTheSameFit) {
  const double radius = 88.33;
  auto raster = [&](double step) {
    std::vector<Vec3> p;
    const int n = static_cast<int>(std::round(4.0 / step));
    for (int i = -n; i <= n; ++i)
      for (int j = -n; j <= n; ++j) {
        const double x = i * step, y = j * step;
        p.emplace_back(x, y, -(x * x + y * y) / (radius + std::sqrt(radius * radius - x * x - y * y)));
      }
    return p;
  };
  JetOptions options;
  options.radius_mm = 2.5;
  options.max_points = 150;
  // Places on both rasters (multiples of 0.2 mm) whose whole 2.5 mm disc lies on the 8 mm square.
  const std::vector<Vec3> dense = raster(0.04), sparse = raster(0.2);
  std::vector<uint32_t> at_dense, at_sparse;
  for (uint32_t i = 0; i < sparse.size(); i += 7) {
    if (sparse[i].head<2>().cwiseAbs().maxCoeff() > 1.5) continue;
    at_sparse.push_back(i);
    for (uint32_t j = 0; j < dense.size(); ++j)
      if ((dense[j] - sparse[i]).norm() < 1e-9) at_dense.push_back(j);
  }
  ASSERT_EQ(at_dense.size(), at_sparse.size());
  ASSERT_GT(at_dense.size(), 20u);
  const std::vector<SurfaceCurvature> kd = JetCurvatureAt(dense, at_dense, options);
  const std::vector<SurfaceCurvature> ks = JetCurvatureAt(sparse, at_sparse, options);
  const double expected = (kIndex - 1) * 1000.0 / radius;
  double worst = 0;
  for (size_t a = 0; a < at_dense.size(); ++a) {
    const SurfacePower pd = PowerFromCurvature(kd[a], kIndex), ps = PowerFromCurvature(ks[a], kIndex);
    EXPECT_NEAR(pd.mean_sphere_dpt, expected, 2e-3) << "point " << at_dense[a];
    EXPECT_NEAR(pd.mean_sphere_dpt, ps.mean_sphere_dpt, 2e-4) << "point " << at_dense[a];
    EXPECT_LT(pd.cylinder_dpt, 5e-4) << "point " << at_dense[a];
    worst = std::max(worst, std::abs(pd.mean_sphere_dpt - ps.mean_sphere_dpt));
  }
  std::printf("[ figures  ] thinned 0.04 mm raster vs 0.2 mm raster: max |mean sphere diff| %.2e D\n",
              worst);
}

TEST(JetCurvature, RepeatedPointsGiveNoFitInsteadOfACrash) {
  std::vector<Vec3> p(40, Vec3(1.0, 2.0, 3.0));  // one position, 40 times
  const std::vector<Vec3> q = p;
  std::vector<Vec3> normals;
  const std::vector<SurfaceCurvature> curv = JetCurvature(q, JetOptions(), &normals);
  ASSERT_EQ(curv.size(), 40u);
  EXPECT_TRUE(std::isnan(curv[0].mean));
  EXPECT_TRUE(std::isnan(normals[0].x()));
}

}  // namespace
}  // namespace lensqc::metrology
