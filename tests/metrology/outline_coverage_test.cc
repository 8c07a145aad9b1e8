// Coverage of a polygon (the edged lens's outline, issue 30) against the disc's ComputeCoverage
// on the same raster, and the polygon's area and point-in-polygon test on known shapes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "common/raster.h"
#include "metrology/deviation_field.h"

namespace lensqc::metrology {
namespace {

using testing::Raster;

std::vector<Vec2> Rectangle(double w, double h, Vec2 centre = Vec2::Zero()) {
  return {centre + Vec2(-w / 2, -h / 2), centre + Vec2(w / 2, -h / 2), centre + Vec2(w / 2, h / 2),
          centre + Vec2(-w / 2, h / 2)};
}

std::vector<Vec2> Circle(double r, int n = 720, Vec2 centre = Vec2::Zero()) {
  std::vector<Vec2> p;
  for (int i = 0; i < n; ++i)
    p.push_back(centre + r * Vec2(std::cos(2 * M_PI * i / n), std::sin(2 * M_PI * i / n)));
  return p;
}

TEST(OutlineGeometry, AreaAndInsideOfKnownShapes) {
  EXPECT_DOUBLE_EQ(PolygonArea(Rectangle(50, 30)), 1500.0);
  std::vector<Vec2> clockwise = Rectangle(50, 30);
  std::reverse(clockwise.begin(), clockwise.end());
  EXPECT_DOUBLE_EQ(PolygonArea(clockwise), 1500.0);
  EXPECT_DOUBLE_EQ(PolygonArea({Vec2(0, 0), Vec2(4, 0)}), 0.0);
  // A concave L: 20 x 20 less its upper right 10 x 10.
  const std::vector<Vec2> l = {Vec2(0, 0), Vec2(20, 0), Vec2(20, 10), Vec2(10, 10), Vec2(10, 20),
                               Vec2(0, 20)};
  EXPECT_DOUBLE_EQ(PolygonArea(l), 300.0);
  EXPECT_TRUE(InsidePolygon(l, Vec2(5, 15)));
  EXPECT_TRUE(InsidePolygon(l, Vec2(15, 5)));
  EXPECT_FALSE(InsidePolygon(l, Vec2(15, 15)));
  EXPECT_FALSE(InsidePolygon(l, Vec2(-1, 5)));
  EXPECT_TRUE(InsidePolygon(clockwise, Vec2(24, 14)));
  EXPECT_FALSE(InsidePolygon(clockwise, Vec2(26, 0)));
  EXPECT_FALSE(InsidePolygon({}, Vec2(0, 0)));
}

TEST(OutlineCoverage, ARasterCoversAnOutlineInsideIt) {
  const Coverage c = ComputeOutlineCoverage(Raster(60), Rectangle(50, 30), {0, 0, 0.9});
  EXPECT_NEAR(c.spacing_mm, 1.0, 1e-9);
  EXPECT_GT(c.fraction, 0.999);
  EXPECT_TRUE(c.sufficient);
  EXPECT_DOUBLE_EQ(c.aperture_area_mm2, 1500.0);
  EXPECT_DOUBLE_EQ(c.aperture_mm, 0.0);
  EXPECT_NEAR(c.covered_area_mm2, 1500.0 * c.fraction, 1e-9);
}

TEST(OutlineCoverage, ACircularOutlineIsCoveredAsTheDisc) {
  for (double d : {60.0, 72.0}) {
    const Coverage disc = ComputeCoverage(Raster(60), {d, 0, 0.9});
    const Coverage poly = ComputeOutlineCoverage(Raster(60), Circle(d / 2), {0, 0, 0.9});
    EXPECT_NEAR(poly.fraction, disc.fraction, 0.005) << d;
    EXPECT_NEAR(poly.aperture_area_mm2, disc.aperture_area_mm2, 0.001 * disc.aperture_area_mm2);
    EXPECT_EQ(poly.sufficient, disc.sufficient) << d;
  }
}

TEST(OutlineCoverage, AnOutlineReachingPastTheMeasurementIsNotCovered) {
  // 70 x 20 mm across a 60 mm raster: the raster reaches about 30.5 mm from its centre (a raster's
  // edge is not a full ring, see the disc's tests), so the part of the outline inside that
  // disc is covered: 85.6 % of it by a fine integration.
  const Coverage wide = ComputeOutlineCoverage(Raster(60), Rectangle(70, 20), {0, 0, 0.9});
  EXPECT_NEAR(wide.fraction, 0.856, 0.01);
  EXPECT_FALSE(wide.sufficient);
  // The upper half of the raster covers the upper half of a centred outline (the reach adds
  // the 1 mm below its lowest row, y = 1, down to y = 0).
  const auto upper = Raster(60, Vec2::Zero(), [](double, double y) { return y > 0; });
  const Coverage half = ComputeOutlineCoverage(upper, Rectangle(40, 30), {0, 0, 0.9});
  EXPECT_NEAR(half.fraction, 0.5, 0.01);
  // An outline placed off the raster's centre: a 20 mm circle about (25, 0) lies 80.8 % inside
  // the 30.5 mm reach; and the spacing as an option.
  const Coverage off = ComputeOutlineCoverage(Raster(60), Circle(10, 360, Vec2(25, 0)), {0, 0, 0.9});
  EXPECT_NEAR(off.fraction, 0.808, 0.01);
  const Coverage tight = ComputeOutlineCoverage(Raster(60), Circle(10, 360, Vec2(25, 0)), {0, 0.3, 0.9});
  EXPECT_LT(tight.fraction, off.fraction);
  // Nothing to cover with: too few points or no polygon.
  EXPECT_EQ(ComputeOutlineCoverage({Vec2(0, 0)}, Rectangle(10, 10), {0, 0, 0.9}).fraction, 0.0);
  EXPECT_EQ(ComputeOutlineCoverage(Raster(60), {Vec2(0, 0), Vec2(1, 0)}, {0, 0, 0.9}).fraction, 0.0);
}

}  // namespace
}  // namespace lensqc::metrology
