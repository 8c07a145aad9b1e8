// DCS sag grids as designs: the interpolating bicubic, its error against the grid and against an
// analytic surface, the conventions through ReadDesign, and unknown nodes.
#include "nurbs/sag_grid_design.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/errors.h"
#include "nurbs/design.h"
#include "test_util.h"

namespace lensqc::nurbs {
namespace {

template <class F>
SagGrid GridOf(F f, double width, double step) {
  SagGrid g;
  g.columns = g.rows = static_cast<int>(std::lround(width / step)) + 1;
  g.width_mm = g.height_mm = width;
  g.z_mm.resize(static_cast<size_t>(g.columns) * g.rows);
  for (int r = 0; r < g.rows; ++r)
    for (int c = 0; c < g.columns; ++c) g.At(c, r) = f(g.X(c), g.Y(r));
  return g;
}

double SphereZ(double x, double y) {
  const double r = 88.0;
  return -(r - std::sqrt(r * r - x * x - y * y));
}

// The design z at (x, y): the parameters of this surface are x and y themselves.
double SurfaceZ(const ExactSurface& s, double x, double y) {
  const SurfacePoint p = s.Evaluate(Vec2(x, y));
  EXPECT_NEAR(p.position.x(), x, 1e-9);
  EXPECT_NEAR(p.position.y(), y, 1e-9);
  return p.position.z();
}

TEST(SagGridDesign, SphereOnHalfMillimetreGridNodesExactBetweenNodesBounded) {
  const SagGrid g = GridOf(SphereZ, 70.0, 0.5);  // 141 x 141 nodes, slopes up to 0.68 at corners
  SagGridCoverage cov;
  const auto s = MakeSagGridSurface(g, "sphere.sdf", &cov);
  EXPECT_EQ(cov.nodes_used, 141u * 141u);
  double node_err = 0;
  for (int r = 0; r < g.rows; r += 5)
    for (int c = 0; c < g.columns; c += 5)
      node_err = std::max(node_err, std::abs(SurfaceZ(*s, g.X(c), g.Y(r)) - g.At(c, r)));
  EXPECT_LE(node_err, 1e-9);
  // Between the nodes: every cell centre and random points, inside the 60 mm aperture and over
  // the whole square.
  double inner = 0, whole = 0;
  std::mt19937_64 rng = lensqc::testing::Rng(88);
  std::uniform_real_distribution<double> u(-35.0, 35.0);
  for (int k = 0; k < 20000; ++k) {
    const double x = k < 19600 ? -35.0 + 0.25 + 0.5 * (k % 140) : u(rng);
    const double y = k < 19600 ? -35.0 + 0.25 + 0.5 * (k / 140) : u(rng);
    const double e = std::abs(SurfaceZ(*s, x, y) - SphereZ(x, y));
    whole = std::max(whole, e);
    if (std::hypot(x, y) <= 30.0) inner = std::max(inner, e);
  }
  std::printf(
      "sphere R 88 mm, 0.5 mm grid: node error %.2e mm; between nodes max %.2e mm within "
      "30 mm radius, %.2e mm over the 70 mm square\n",
      node_err, inner, whole);
  EXPECT_LT(inner, 1e-8);
  EXPECT_LT(whole, 1e-7);
  EXPECT_GT(s->Evaluate(s->Domain().Center()).normal.z(), 0.99);
}

TEST(SagGridDesign, ReadDesignKeepsTheConventions) {
  // z = 0.01 x - 0.02 y + 1e-4 x^2 y: cubic in each variable, so the interpolant is exact and a
  // swapped row order or a flipped sign shows at once.
  const auto f = [](double x, double y) { return 0.01 * x - 0.02 * y + 1e-4 * x * x * y; };
  SagGrid g = GridOf(f, 20.0, 1.0);
  g.eye = "L";
  const auto path = lensqc::testing::ScratchDir() / "plane.sdf";
  WriteSagGrid(g, path, {.decimals = 9});
  // Row 0 of the file is +y: its first value is f(-10, +10).
  const SagGrid back = ReadSagGrid(path);
  EXPECT_NEAR(back.At(0, 0), f(-10, 10), 1e-9);
  const Design d = ReadDesign(path);
  EXPECT_EQ(d.format, "SDF");
  EXPECT_EQ(d.declared_unit, "mm");
  ASSERT_EQ(d.faces.size(), 1u);
  EXPECT_EQ(d.faces[0].surface_type, "BSplineSurface");
  EXPECT_NEAR(d.faces[0].projected_area_xy_mm2, 400.0, 1.0);
  EXPECT_NE(d.selection_rule.find("21 x 21 nodes"), std::string::npos) << d.selection_rule;
  for (const Vec2& p : {Vec2(3.3, 7.1), Vec2(-9.5, -2.25), Vec2(0.1, 9.9)})
    EXPECT_NEAR(SurfaceZ(*d.surface, p.x(), p.y()), f(p.x(), p.y()), 2e-9);
  const UvBox box = d.surface->Domain();
  EXPECT_NEAR(box.min.x(), -10.0, 1e-12);
  EXPECT_NEAR(box.max.y(), 10.0, 1e-12);
  const Aabb b = d.surface->Bounds();  // OpenCASCADE widens a box by 1e-7 mm
  EXPECT_NEAR(b.min.x(), -10.0, 1e-6);
  EXPECT_NEAR(b.max.y(), 10.0, 1e-6);
  // The normal faces +z (the measured side) whatever the slope.
  EXPECT_GT(d.surface->Evaluate(Vec2(0, 0)).normal.z(), 0.99);
  DesignReadOptions second_face;
  second_face.face = 1;
  EXPECT_THROW(ReadDesign(path, second_face), InvalidInputError);
}

TEST(SagGridDesign, UnknownNodesLeaveTheLargestKnownRectangle) {
  SagGrid g = GridOf(SphereZ, 60.0, 1.0);  // 61 x 61
  for (int r = 0; r < g.rows; ++r)
    for (int c = 0; c < g.columns; ++c)
      if (std::hypot(g.X(c), g.Y(r)) > 20.0) g.At(c, r) = std::nan("");
  SagGridCoverage cov;
  const auto s = MakeSagGridSurface(g, "disk.sdf", &cov);
  EXPECT_LT(cov.nodes_used, cov.nodes_known);
  // Every node of the rectangle is known, and it is centred on the disk (the ties' rule).
  for (int r = cov.first_row; r <= cov.last_row; ++r)
    for (int c = cov.first_column; c <= cov.last_column; ++c)
      ASSERT_TRUE(std::isfinite(g.At(c, r)));
  EXPECT_EQ(cov.first_column + cov.last_column, 60);
  EXPECT_EQ(cov.first_row + cov.last_row, 60);
  // The inscribed square of a 20 mm disk is 28.3 mm wide: 28 or 29 nodes; area beats squareness.
  EXPECT_GE((cov.last_column - cov.first_column + 1) * (cov.last_row - cov.first_row + 1), 28 * 28);
  const UvBox box = s->Domain();
  EXPECT_NEAR(box.max.x(), g.X(cov.last_column), 1e-12);
  EXPECT_NEAR(box.max.y(), g.Y(cov.first_row), 1e-12);
  // Fewer than 4 x 4 known nodes: an error naming the file.
  SagGrid tiny = GridOf(SphereZ, 10.0, 1.0);
  for (int r = 0; r < tiny.rows; ++r)
    for (int c = 0; c < tiny.columns; ++c)
      if (r > 2 || c > 2) tiny.At(c, r) = std::nan("");
  try {
    MakeSagGridSurface(tiny, "tiny.sdf");
    FAIL();
  } catch (const InvalidInputError& e) {
    EXPECT_EQ(std::string(e.what()),
              "tiny.sdf: no 4 x 4 block of known nodes to interpolate (9 of 121 nodes known)");
  }
}

}  // namespace
}  // namespace lensqc::nurbs
