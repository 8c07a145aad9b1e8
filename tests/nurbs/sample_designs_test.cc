#include "nurbs/sample_designs.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "core/errors.h"
#include "core/log.h"
#include "core/power.h"
#include "nurbs_test_util.h"

namespace lensqc::nurbs {
namespace {

TEST(SampleDesigns, ApexAtOriginNormalUpAndBlankCovered) {
  for (const auto& [name, spec] : testing::AllSampleSpecs()) {
    SCOPED_TRACE(name);
    const auto s = MakeSampleDesign(spec);
    if (spec.kind != SampleDesignKind::kProgressive) {
      const FootPoint apex = s->Project(Vec3(0, 0, 1));
      EXPECT_LT(apex.position.norm(), 1e-9);
      EXPECT_LT((apex.normal - Vec3::UnitZ()).norm(), 1e-9);
      EXPECT_NEAR(apex.signed_distance_mm, 1.0, 1e-9);
    } else {
      // The corridor's add starts above the origin (y_fit = 4 mm): z(0, 0) = -F(0), not 0.
      const Vec3 origin = s->Evaluate(Vec2(0, 0)).position;
      EXPECT_NEAR(origin.z(), SampleDesignZ(spec, 0, 0), 1e-9);
      EXPECT_LT(origin.z(), -1e-5);
    }
    // Every point of the 70 mm blank's rim has an inside foot point on the surface.
    for (int k = 0; k < 72; ++k) {
      const double a = k * M_PI / 36;
      const Vec3 rim(35 * std::cos(a), 35 * std::sin(a), 0);
      const Vec3 on = Vec3(rim.x(), rim.y(), SampleDesignZ(spec, rim.x(), rim.y()));
      const FootPoint fp = s->Project(on);
      EXPECT_TRUE(fp.inside) << "rim angle " << a;
      EXPECT_LT(std::abs(fp.signed_distance_mm), 1e-5) << "rim angle " << a;
      EXPECT_GT(fp.normal.z(), 0.8);
    }
    const Aabb box = s->Bounds();
    EXPECT_LT(box.min.x(), -35);
    EXPECT_GT(box.max.y(), 35);
    if (spec.kind != SampleDesignKind::kProgressive) {
      EXPECT_NEAR(box.max.z(), 0.0, 1e-6);
    }
  }
}

TEST(SampleDesigns, SphereCurvatureIsExact) {
  SampleDesignSpec spec;
  spec.radius_mm = 88.33;
  const auto s = MakeSampleDesign(spec);
  const Vec3 centre(0, 0, -88.33);
  for (const Vec2& uv : testing::UvGrid(s->Domain(), 9)) {
    const SurfacePoint p = s->Evaluate(uv);
    EXPECT_NEAR((p.position - centre).norm(), 88.33, 1e-9);
    EXPECT_LT((p.normal - (p.position - centre) / 88.33).norm(), 1e-9);
    const SurfaceCurvature c = s->Curvature(uv);
    EXPECT_NEAR(c.mean, 1 / 88.33, 1e-9);
    EXPECT_NEAR(c.k1, 1 / 88.33, 1e-9);
    EXPECT_NEAR(c.k2, 1 / 88.33, 1e-9);
    EXPECT_NEAR(c.gaussian, 1 / (88.33 * 88.33), 1e-11);
  }
}

TEST(SampleDesigns, ToricCurvaturesAndDirections) {
  for (double axis_deg : {0.0, 30.0}) {
    SampleDesignSpec spec;
    spec.kind = SampleDesignKind::kToric;
    spec.radius_x_mm = 80;
    spec.radius_y_mm = 100;
    spec.axis_deg = axis_deg;
    const auto s = MakeSampleDesign(spec);
    const double a = axis_deg * M_PI / 180;
    const Vec3 x_dir(std::cos(a), std::sin(a), 0), y_dir(-std::sin(a), std::cos(a), 0);
    const SurfaceCurvature c = s->Curvature(s->Project(Vec3(0, 0, 0)).uv);
    EXPECT_NEAR(c.k1, 1.0 / 80, 1e-9);
    EXPECT_NEAR(c.k2, 1.0 / 100, 1e-9);
    EXPECT_NEAR(std::abs(c.dir1.dot(x_dir)), 1.0, 1e-9);
    EXPECT_NEAR(std::abs(c.dir2.dot(y_dir)), 1.0, 1e-9);
    EXPECT_FALSE(c.umbilic);
    // The surface is the torus of the closed form everywhere on the patch.
    for (const Vec2& uv : testing::UvGrid(s->Domain(), 7)) {
      const Vec3 p = s->Evaluate(uv).position;
      EXPECT_NEAR(p.z(), SampleDesignZ(spec, p.x(), p.y()), 1e-9);
    }
    // At n = 1.5: plus cylinder 500 (1/80 - 1/100) = 1.25 D, axis along the weaker (y) meridian.
    const SurfacePower power = PowerFromCurvature(c, 1.5);
    EXPECT_NEAR(power.cylinder_dpt, 1.25, 1e-6);
    EXPECT_NEAR(power.axis_deg, 90 + axis_deg, 1e-6);
  }
}

// The polynomial samples interpolate their formula; report the largest error over the patch.
TEST(SampleDesigns, InterpolationErrorAgainstFormula) {
  for (const auto& [name, spec] : testing::AllSampleSpecs()) {
    if (spec.kind == SampleDesignKind::kSphere || spec.kind == SampleDesignKind::kToric) continue;
    SCOPED_TRACE(name);
    const auto s = MakeSampleDesign(spec);
    double worst = 0;
    const UvBox box = s->Domain();
    for (double x = box.min.x(); x <= box.max.x(); x += 0.3125 * 0.55)
      for (double y = box.min.y(); y <= box.max.y(); y += 0.3125 * 0.55) {
        const Vec3 p = s->Evaluate(Vec2(x, y)).position;  // u = x, v = y for these samples
        EXPECT_NEAR(p.x(), x, 1e-9);
        EXPECT_NEAR(p.y(), y, 1e-9);
        worst = std::max(worst, std::abs(p.z() - SampleDesignZ(spec, x, y)));
      }
    RecordProperty("max_interpolation_error_mm", std::to_string(worst));
    std::printf("[ info     ] %s: largest |z - formula| over the patch: %.3e mm\n", name.c_str(),
                worst);
    EXPECT_LT(worst, 1e-5);
  }
}

// Along the corridor x = 0 of z = f(x, y) (f_x = f_xy = 0 there) the principal curvatures are
// -f_xx / sqrt(1 + f_y^2) across and -f_yy / (1 + f_y^2)^1.5 along. The design makes them equal
// (an exact umbilic line) and its near point y_near exactly base + add; to reach it there, c_max is
// 8.6 % above the first-order A / (1000 (n - 1)), so between the ends the add is A s(t) within 9 %.
TEST(SampleDesigns, ProgressiveCorridorShowsTheAdd) {
  SampleDesignSpec spec;
  spec.kind = SampleDesignKind::kProgressive;
  const auto s = MakeSampleDesign(spec);
  const double n = spec.refractive_index, h = 1e-2;
  const auto f = [&](double x, double y) { return SampleDesignZ(spec, x, y); };
  double previous_add = -1;
  for (double y = 12; y >= -24; y -= 2) {
    SCOPED_TRACE("y " + std::to_string(y));
    const double t = std::clamp((spec.y_fit_mm - y) / (spec.y_fit_mm - spec.y_near_mm), 0.0, 1.0);
    const double nominal_add = spec.add_dpt * t * t * t * (10 - 15 * t + 6 * t * t);
    const double fy = (f(0, y + h) - f(0, y - h)) / (2 * h);
    const double fxx = (f(h, y) - 2 * f(0, y) + f(-h, y)) / (h * h);
    const double fyy = (f(0, y + h) - 2 * f(0, y) + f(0, y - h)) / (h * h);
    const double k_across = -fxx / std::sqrt(1 + fy * fy);
    const double k_along = -fyy / std::pow(1 + fy * fy, 1.5);
    // The formula: umbilic to the finite differences' error.
    EXPECT_NEAR(k_across, k_along, 1e-4 / (1000 * (n - 1))) << "y " << y;
    const SurfaceCurvature c = s->Curvature(Vec2(0, y));
    // The B-spline (0.5 mm grid) has the formula's curvatures to 0.005 D.
    EXPECT_NEAR(c.k1 + c.k2, k_across + k_along, 5e-3 / (1000 * (n - 1))) << "y " << y;
    const SurfacePower p = PowerFromCurvature(c, n);
    EXPECT_LT(p.cylinder_dpt, 5e-3) << "y " << y;
    const double add = p.mean_sphere_dpt - spec.base_dpt;
    if (y < spec.y_near_mm) continue;  // below, the growing slope shortens the add
    EXPECT_NEAR(add, nominal_add, 0.09 * nominal_add + 5e-3) << "y " << y;
    if (y > spec.y_near_mm) {
      EXPECT_GE(add, previous_add - 2e-3);  // grows down the corridor
    }
    previous_add = add;
  }
  // Distance zone: the base curve exactly; near point: base plus the add exactly.
  EXPECT_NEAR(PowerFromCurvature(s->Curvature(Vec2(0, 10)), n).mean_sphere_dpt, 5.0, 1e-3);
  EXPECT_NEAR(PowerFromCurvature(s->Curvature(Vec2(0, -14)), n).mean_sphere_dpt, 7.0, 5e-3);
}

// The progressive's formula is the header's, term by term: on the corridor z(0, y) = z_base - F(y)
// (which gives c_max), and off it z_base - E[F(y + |x| Z)] + e(y) x^2 / 2 exp(-x^2 / (2 L^2)), the
// expectation here by Simpson's rule over z in [-9, 9] (its error is below 1e-12 mm) against the
// sample's closed form from truncated normal moments.
TEST(SampleDesigns, ProgressiveFormulaIsTheGaussianBlendOfTheCorridor) {
  SampleDesignSpec spec;
  spec.kind = SampleDesignKind::kProgressive;
  const double base_r = 1000 * (spec.refractive_index - 1) / spec.base_dpt;
  const double len = spec.y_fit_mm - spec.y_near_mm;
  const auto z_base = [&](double x, double y) {
    return -(base_r - std::sqrt(base_r * base_r - x * x - y * y));
  };
  // F / c_max and its first two derivatives / c_max, from the header's closed form.
  const auto shape = [&](double y, int derivative) {
    const double t = (spec.y_fit_mm - y) / len;
    if (t <= 0) return 0.0;
    if (t >= 1) {
      const double d = t - 1;
      const double v[3] = {len * len * (1.0 / 7 + d / 2 + d * d / 2), -len * (0.5 + d), 1.0};
      return v[derivative];
    }
    const double v[3] = {len * len * std::pow(t, 5) * (t * t / 7 - t / 2 + 0.5),
                         -len * std::pow(t, 4) * (t * t - 3 * t + 2.5),
                         std::pow(t, 3) * (10 - 15 * t + 6 * t * t)};
    return v[derivative];
  };
  const double y_low = -30;
  const double c_max = (z_base(0, y_low) - SampleDesignZ(spec, 0, y_low)) / shape(y_low, 0);
  // 8.6 % above the first-order c = A / (1000 (n - 1)), so that the near point has the add.
  EXPECT_NEAR(c_max * 1000 * (spec.refractive_index - 1) / spec.add_dpt, 1.086, 0.001);
  double worst = 0;
  for (double x : {-30.0, -12.5, -3.0, -0.25, 0.0, 1e-3, 2.0, 7.5, 21.0, 35.0})
    for (double y : {-35.0, -20.0, -14.0, -9.0, -2.5, 0.0, 3.75, 4.0, 11.0, 35.0}) {
      const double rho = std::sqrt(base_r * base_r - y * y);
      const double slope = -y / rho - c_max * shape(y, 1), c = c_max * shape(y, 2);
      const double z_xx = -1 / rho - c, z_yy = -base_r * base_r / (rho * rho * rho) - c;
      const double e = z_yy / (1 + slope * slope) - z_xx;
      const int steps = 3600;
      const double h = 18.0 / steps;
      double blur = 0;
      for (int i = 0; i <= steps; ++i) {
        const double z = -9 + i * h, w = (i == 0 || i == steps) ? 1 : (i % 2 ? 4 : 2);
        blur += w * c_max * shape(y + std::abs(x) * z, 0) * std::exp(-0.5 * z * z);
      }
      blur *= h / 3 / std::sqrt(2 * M_PI);
      const double expected =
          z_base(x, y) - blur + 0.5 * e * x * x * std::exp(-0.5 * x * x / (len * len));
      worst = std::max(worst, std::abs(SampleDesignZ(spec, x, y) - expected));
    }
  EXPECT_LT(worst, 1e-10);
  std::printf("[ info     ] progressive formula vs quadrature: %.1e mm\n", worst);
}

// The lateral blend keeps the progressive's power maps those of a real lens: inside the 60 mm
// aperture the cylinder stays below 3 D for a +2.00 D add (Minkwitz lets it grow off the corridor
// at twice the add's gradient, not without bound) and the mean sphere between base and base + add
// (plus 3 %: the corridor's c_max); the same, scaled, for the smallest and largest adds accepted.
TEST(SampleDesigns, ProgressivePeripheralCylinderIsRealistic) {
  for (double add_dpt : {1.0, 2.0, 3.0}) {
    SCOPED_TRACE("add " + std::to_string(add_dpt));
    SampleDesignSpec spec;
    spec.kind = SampleDesignKind::kProgressive;
    spec.add_dpt = add_dpt;
    const auto s = MakeSampleDesign(spec);
    double cyl_max = 0, ms_min = 1e9, ms_max = -1e9;
    for (double x = -30; x <= 30; x += 1)
      for (double y = -30; y <= 30; y += 1) {
        if (x * x + y * y > 900) continue;
        const SurfacePower p = PowerFromCurvature(s->Curvature(Vec2(x, y)), spec.refractive_index);
        cyl_max = std::max(cyl_max, p.cylinder_dpt);
        ms_min = std::min(ms_min, p.mean_sphere_dpt);
        ms_max = std::max(ms_max, p.mean_sphere_dpt);
      }
    std::printf("[ info     ] add %.1f D: cylinder <= %.3f D, mean sphere %.3f..%.3f D\n", add_dpt,
                cyl_max, ms_min, ms_max);
    EXPECT_LT(cyl_max, 1.5 * add_dpt);
    EXPECT_GT(cyl_max, 0.5 * add_dpt);  // Minkwitz: a progressive surface cannot avoid it
    EXPECT_GT(ms_min, spec.base_dpt - 0.05);
    EXPECT_LT(ms_max, spec.base_dpt + 1.03 * add_dpt);
  }
}

// --side back: the front sample mirrored in z, a concave surface measured from +z. Its points are
// the front's with z negated, its normal still points to +z (the measured side), so a probe ball
// offset along it lies above the surface, and every curvature changes sign (concave from +z).
TEST(SampleDesigns, BackSurfaceIsTheFrontMirroredInZ) {
  for (auto [name, spec] : testing::AllSampleSpecs()) {
    SCOPED_TRACE(name);
    const auto front = MakeSampleDesign(spec);
    spec.side = SampleSide::kBack;
    const auto back = MakeSampleDesign(spec);
    EXPECT_NE(back->Describe().find("back surface"), std::string::npos) << back->Describe();
    SampleDesignSpec front_spec = spec;
    front_spec.side = SampleSide::kFront;
    for (const Vec2& xy : {Vec2(0, 0), Vec2(12, -7), Vec2(-20, 15), Vec2(0, -16), Vec2(29, 3)}) {
      SCOPED_TRACE(Str(xy.x(), ", ", xy.y()));
      const Vec3 on_back(xy.x(), xy.y(), SampleDesignZ(spec, xy.x(), xy.y()));
      const Vec3 on_front(xy.x(), xy.y(), SampleDesignZ(front_spec, xy.x(), xy.y()));
      EXPECT_EQ(on_back.z(), -on_front.z());
      const FootPoint b = back->Project(on_back);
      const FootPoint f = front->Project(on_front);
      ASSERT_TRUE(b.inside && f.inside);
      EXPECT_NEAR(b.signed_distance_mm, 0.0, 1e-6);
      EXPECT_NEAR(f.signed_distance_mm, 0.0, 1e-6);
      // The normal points to the measured side, +z: a point 1 mm above lies about 1 mm off it
      // (less where the surface is steep).
      EXPECT_GT(b.normal.z(), 0.8);
      const double above = back->Project(on_back + Vec3::UnitZ()).signed_distance_mm;
      EXPECT_GT(above, 0.9);
      EXPECT_LE(above, 1.0 + 1e-9);
      // The back's normal is the front's mirrored; k1, k2 are the front's -k2, -k1.
      EXPECT_NEAR(b.normal.x(), -f.normal.x(), 1e-6);
      EXPECT_NEAR(b.normal.y(), -f.normal.y(), 1e-6);
      const SurfaceCurvature cb = back->Curvature(b.uv), cf = front->Curvature(f.uv);
      EXPECT_NEAR(cb.k1, -cf.k2, 1e-7);
      EXPECT_NEAR(cb.k2, -cf.k1, 1e-7);
      EXPECT_LT(cb.mean, 0.0);
    }
  }
}

TEST(SampleDesigns, InvalidSpecsAreRejected) {
  SampleDesignSpec spec;
  spec.radius_mm = 30;  // below the 36 mm blank radius plus margin
  EXPECT_THROW(MakeSampleDesign(spec), InvalidInputError);
  spec = {};
  spec.kind = SampleDesignKind::kProgressive;
  spec.add_dpt = 3.5;
  EXPECT_THROW(MakeSampleDesign(spec), InvalidInputError);
  spec = {};
  spec.grid_step_mm = 1.0 / 3;
  EXPECT_THROW(spec.Validate(), InvalidInputError);
  // A 10 D base with the near point 30 mm down: the slope there (above 0.7) caps the profile's
  // curvature below base + 3 D whatever c_max is.
  spec = {};
  spec.kind = SampleDesignKind::kProgressive;
  spec.base_dpt = 10;
  spec.add_dpt = 3;
  spec.y_near_mm = -30;
  try {
    spec.Validate();
    FAIL();
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("y_near_mm"), std::string::npos) << e.what();
  }
  EXPECT_THROW(ParseSampleDesignKind("cylinder"), InvalidInputError);
  EXPECT_EQ(ParseSampleDesignKind("progressive"), SampleDesignKind::kProgressive);
  try {
    spec = {};
    spec.kind = SampleDesignKind::kToric;
    spec.radius_y_mm = 10;
    spec.Validate();
    FAIL();
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("radius_y_mm"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace lensqc::nurbs
