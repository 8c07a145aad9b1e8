// The test fixtures themselves must be right: derivatives against finite differences, curvature
// and foot points against closed forms.
#include "common/analytic_surfaces.h"

#include <gtest/gtest.h>

#include <memory>

#include "test_util.h"

namespace lensqc::testing {
namespace {

std::vector<std::unique_ptr<HeightFieldSurface>> AllFixtures() {
  std::vector<std::unique_ptr<HeightFieldSurface>> v;
  v.push_back(std::make_unique<SphereSurface>(TestSphere()));
  v.push_back(std::make_unique<ToricSurface>(TestToric()));
  v.push_back(std::make_unique<ConicAsphereSurface>(TestAsphere()));
  v.push_back(std::make_unique<FreeformSurface>(TestFreeform()));
  return v;
}

TEST(AnalyticSurfaces, DerivativesMatchFiniteDifferences) {
  const double h = 1e-4;
  for (const auto& s : AllFixtures())
    for (const Vec2& uv : {Vec2(0, 0), Vec2(12.5, -7), Vec2(-20, 21), Vec2(3, 30)}) {
      const HeightJet j = s->Jet(uv.x(), uv.y());
      const HeightJet xp = s->Jet(uv.x() + h, uv.y()), xm = s->Jet(uv.x() - h, uv.y());
      const HeightJet yp = s->Jet(uv.x(), uv.y() + h), ym = s->Jet(uv.x(), uv.y() - h);
      EXPECT_NEAR(j.hx, (xp.h - xm.h) / (2 * h), 1e-8) << s->Describe();
      EXPECT_NEAR(j.hy, (yp.h - ym.h) / (2 * h), 1e-8) << s->Describe();
      EXPECT_NEAR(j.hxx, (xp.hx - xm.hx) / (2 * h), 1e-7) << s->Describe();
      EXPECT_NEAR(j.hxy, (yp.hx - ym.hx) / (2 * h), 1e-7) << s->Describe();
      EXPECT_NEAR(j.hxy, (xp.hy - xm.hy) / (2 * h), 1e-7) << s->Describe();
      EXPECT_NEAR(j.hyy, (yp.hy - ym.hy) / (2 * h), 1e-7) << s->Describe();
    }
}

TEST(AnalyticSurfaces, ApexCurvatureAndNormal) {
  const SphereSurface sphere = TestSphere();
  const SurfaceCurvature c = sphere.Curvature(Vec2(10, 5));
  EXPECT_NEAR(c.k1, 1 / 88.0, 1e-12);
  EXPECT_NEAR(c.k2, 1 / 88.0, 1e-12);
  const ToricSurface toric = TestToric();
  const SurfaceCurvature t = toric.Curvature(Vec2(0, 0));
  EXPECT_NEAR(t.k1, 1 / 80.0, 1e-12);   // along y
  EXPECT_NEAR(t.k2, 1 / 100.0, 1e-12);  // along x
  EXPECT_NEAR(std::abs(t.dir1.y()), 1.0, 1e-9);
  for (const auto& s : AllFixtures()) {
    EXPECT_LT((s->Evaluate(Vec2(0, 0)).normal - Vec3::UnitZ()).norm(), 1e-15) << s->Describe();
    EXPECT_LT(s->Evaluate(Vec2(0, 0)).position.norm(), 1e-15) << s->Describe();
  }
}

TEST(AnalyticSurfaces, ToricIsATorus) {
  // Every point lies at distance Ry from the circle of radius Rx - Ry about the axis through
  // (0, 0, -Rx) along y.
  const ToricSurface toric = TestToric();
  for (const Vec2& uv : {Vec2(10, 3), Vec2(-25, 12), Vec2(5, -30)}) {
    const Vec3 p = toric.Evaluate(uv).position;
    const double rho = std::hypot(p.x(), p.z() + 100.0);
    EXPECT_NEAR(std::hypot(rho - 20.0, p.y()), 80.0, 1e-10);
  }
}

TEST(AnalyticSurfaces, SphereFootPointsAreExact) {
  const SphereSurface sphere = TestSphere();
  auto rng = Rng(5);
  std::uniform_real_distribution<double> u(-25, 25), d(-2, 2);
  for (int k = 0; k < 50; ++k) {
    const Vec3 q(u(rng), u(rng), d(rng));
    const FootPoint f = sphere.Project(q);
    ASSERT_TRUE(f.converged);
    const double expected = (q - Vec3(0, 0, -88)).norm() - 88;
    EXPECT_NEAR(f.signed_distance_mm, expected, 1e-12);
    EXPECT_LT((f.position - Vec3(0, 0, -88) - 88 * (q - Vec3(0, 0, -88)).normalized()).norm(),
              1e-10);
  }
  EXPECT_FALSE(sphere.Project(Vec3(40, 0, -10)).inside);
}

TEST(AnalyticSurfaces, FootPointsAreOrthogonalOnEveryFixture) {
  auto rng = Rng(6);
  std::uniform_real_distribution<double> u(-28, 28), d(-1, 1);
  for (const auto& s : AllFixtures())
    for (int k = 0; k < 30; ++k) {
      const Vec2 uv(u(rng), u(rng));
      if (uv.norm() > 30) continue;
      const SurfacePoint p = s->Evaluate(uv);
      const double offset = d(rng);
      const FootPoint f = s->Project(p.position + offset * p.normal);
      ASSERT_TRUE(f.converged) << s->Describe();
      EXPECT_NEAR(f.signed_distance_mm, offset, 1e-11) << s->Describe();
      EXPECT_LT((f.uv - uv).norm(), 1e-9) << s->Describe();
    }
}

TEST(AnalyticSurfaces, TessellationMeetsItsChord) {
  const ToricSurface toric = TestToric();
  const Tessellation t = toric.Tessellate(0.005);
  EXPECT_GT(t.mesh.NumTriangles(), 100u);
  EXPECT_LE(t.achieved_chord_mm, 0.005);
  EXPECT_NO_THROW(t.mesh.Validate());
}

}  // namespace
}  // namespace lensqc::testing
