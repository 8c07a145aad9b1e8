#include "render/software_depth.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "core/errors.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"
#include "render/test_meshes.h"

namespace lensqc::render {
namespace {

// A view looking down -z at pixel coordinates = world x, y: pixel centre (i, j) at world (i, j).
View PixelAlignedView(int width, int height) {
  View view;
  view.width_px = width;
  view.height_px = height;
  view.half_width_mm = 0.5 * width;
  view.half_height_mm = 0.5 * height;
  // world x = px puts the view's x = px - (width - 1) / 2 (the image centre between centres).
  view.view_from_world = Rigid3d(Eigen::Quaterniond::Identity(),
                                 Vec3(-0.5 * (width - 1), -0.5 * (height - 1), -50.0));
  view.near_mm = 1.0;
  view.far_mm = 100.0;
  return view;
}

TEST(SoftwareDepth, TiltedPlaneMatchesAnalyticEyeDepthInBothProjections) {
  const Mesh plane = TiltedPlaneMesh();
  for (const View& view : TiltedPlaneViews()) {
    const DepthImage image = RasteriseDepth(plane, Rigid3d(), view);
    EXPECT_EQ(image.CoveredCount(), 96u * 96u);
    // Float storage of a depth near 60 mm: 4e-6 mm; the GPU's float interpolation gets 1e-4.
    EXPECT_LT(WorstTiltedPlaneDepthError(image, view), 1e-5)
        << "projection " << static_cast<int>(view.projection);
  }
}

// The cap's flat triangles lie inside the sphere: the drawn depth is the sphere's plus at most
// the chord sag, never less (the same bound as the EGL renderer's test, with float tolerance).
TEST(SoftwareDepth, SphereCapIsTheSphereWithinTheChordSag) {
  const Mesh cap = SphereCapMesh();
  const double cos_max = std::sqrt(1 - 2 * kCapHalf * kCapHalf / (kSphereRadius * kSphereRadius));
  const double normal_sag = std::pow(kCapStep / cos_max, 2) / (4 * kSphereRadius);
  const View view = OrthographicViewAlong(CapBox(), Vec3(0, 0, -1), 128, 1.0);
  const DepthImage image = RasteriseDepth(cap, Rigid3d(), view);
  double lowest = 0, largest = 0;
  int checked = 0;
  for (int row = 0; row < image.height; ++row)
    for (int col = 0; col < image.width; ++col) {
      const double expected = RayDepth(view, col, row, SphereImplicit);
      if (!std::isfinite(expected)) continue;
      const Vec3 hit = view.UnprojectDepth(Vec2(col, row), expected);
      if (std::abs(hit.x()) > kCapHalf - 0.5 || std::abs(hit.y()) > kCapHalf - 0.5) continue;
      ASSERT_TRUE(image.Covered(col, row)) << col << " " << row;
      const double diff = image.At(col, row) - expected;
      lowest = std::min(lowest, diff);
      largest = std::max(largest, diff);
      ++checked;
    }
  EXPECT_GT(checked, 5000);
  EXPECT_GT(lowest, -1e-5);
  EXPECT_LT(largest, 1.5 * normal_sag);
  EXPECT_GT(largest, 0.2 * normal_sag);
}

// OpenGL's rule: a square from pixel centre a to pixel centre b covers [a, b) in each direction,
// and a grid of triangles whose vertices all sit on pixel centres covers each pixel inside it
// once, with no gap on an edge or at a vertex.
TEST(SoftwareDepth, CoverageIsHalfOpenAndWatertightOnPixelCentres) {
  const View view = PixelAlignedView(24, 20);
  const Mesh one = Square(3, 13, 2, 12, 0.0);
  const DepthImage square = RasteriseDepth(one, Rigid3d(), view);
  for (int row = 0; row < view.height_px; ++row)
    for (int col = 0; col < view.width_px; ++col)
      EXPECT_EQ(square.Covered(col, row), col >= 3 && col < 13 && row >= 2 && row < 12)
          << col << " " << row;

  // Vertices on every pixel centre and on half pixels, triangles of both diagonals.
  Mesh grid = HeightField([](double x, double y) { return 0.01 * x + 0.02 * y; }, 3, 13, 2, 12,
                          20, 10);
  Mesh flipped = HeightField([](double x, double y) { return 0.01 * x + 0.02 * y; }, 3, 13, 2,
                             12, 10, 20);
  for (auto& t : flipped.triangles) std::swap(t[1], t[2]);  // the other winding
  for (const Mesh* m : {&grid, &flipped}) {
    const DepthImage image = RasteriseDepth(*m, Rigid3d(), view);
    EXPECT_EQ(image.CoveredCount(), 100u);
    for (int row = 2; row < 12; ++row)
      for (int col = 3; col < 13; ++col) {
        ASSERT_TRUE(image.Covered(col, row)) << col << " " << row;
        EXPECT_NEAR(image.At(col, row), 50.0 - (0.01 * col + 0.02 * row), 1e-5);
      }
  }
}

// A pixel centre exactly on a vertex or an edge shared by triangles around it, their other
// corners anywhere (off the pixel grid): it is covered (the old floating-point edge functions
// left some such centres in no triangle).
TEST(SoftwareDepth, ACentreOnASharedVertexOrEdgeIsNeverAHole) {
  const View view = PixelAlignedView(64, 64);
  std::mt19937_64 rng(14);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const Vec3 centre(32, 32, 1.0);
  int fans = 0, edges = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    // A fan of 3 to 8 triangles around a vertex on pixel centre (32, 32).
    const int k = 3 + trial % 6;
    Mesh fan;
    fan.vertices.push_back(centre);
    std::vector<double> angles;
    // Gaps under 180 deg (at most 1.3 of 120 deg for three), so that the fan surrounds the vertex.
    for (int i = 0; i < k; ++i) angles.push_back((i + 0.3 * unit(rng)) * 2 * M_PI / k);
    for (double a : angles) {
      const double r = 0.7 + 9 * unit(rng);
      fan.vertices.emplace_back(32 + r * std::cos(a), 32 + r * std::sin(a), 1.0 + unit(rng));
    }
    for (int i = 0; i < k; ++i)
      fan.triangles.push_back({0u, static_cast<uint32_t>(1 + i), static_cast<uint32_t>(1 + (i + 1) % k)});
    if (trial % 2) for (auto& t : fan.triangles) std::swap(t[1], t[2]);  // either winding
    fans += RasteriseDepth(fan, Rigid3d(), view).Covered(32, 32);
    // Two triangles on either side of an edge through pixel centre (32, 32), the edge's ends on
    // the 1/65536 px grid (so that the centre lies on it exactly) but off the pixel grid.
    const double dx = std::floor(1 + 60000 * unit(rng)) / 65536.0,
                 dy = std::floor(-30000 + 60000 * unit(rng)) / 65536.0;
    const double s = 1 + std::floor(5 * unit(rng)), t = 1 + std::floor(5 * unit(rng));
    Mesh pair;
    const double len = std::hypot(dx, dy), along = unit(rng) - 0.5;
    const double nx = -dy / len, ny = dx / len;  // the edge's left
    pair.vertices = {Vec3(32 - s * dx, 32 - s * dy, 1), Vec3(32 + t * dx, 32 + t * dy, 1),
                     Vec3(32 + 3 * nx + along * dx, 32 + 3 * ny + along * dy, 2),
                     Vec3(32 - 3 * nx - along * dx, 32 - 3 * ny - along * dy, 2)};
    pair.triangles = {{0, 1, 2}, {1, 0, 3}};
    edges += RasteriseDepth(pair, Rigid3d(), view).Covered(32, 32);
  }
  EXPECT_EQ(fans, 2000);
  EXPECT_EQ(edges, 2000);
}

TEST(SoftwareDepth, NearestSurfaceWinsAndClippingIsOpenGls) {
  const View view = PixelAlignedView(16, 16);
  Mesh two = Square(-10, 30, -10, 30, 0.0);
  const Mesh upper = Square(2, 8, 2, 8, 1.0);
  for (const auto& t : upper.triangles) two.triangles.push_back({t[0] + 4, t[1] + 4, t[2] + 4});
  two.vertices.insert(two.vertices.end(), upper.vertices.begin(), upper.vertices.end());
  const DepthImage image = RasteriseDepth(two, Rigid3d(), view);
  EXPECT_FLOAT_EQ(image.At(4, 4), 49.0f);
  EXPECT_FLOAT_EQ(image.At(12, 12), 50.0f);

  // A plane falling through the far plane (eye depth 50 + 50 x / 8.5: 100 at x = 8.5): what lies
  // beyond is not drawn.
  const Mesh ramp = HeightField([](double x, double) { return -50.0 * x / 8.5; }, -1, 17, -1, 17,
                                4, 4);
  const DepthImage clipped = RasteriseDepth(ramp, Rigid3d(), view);
  for (int col = 0; col < 16; ++col) EXPECT_EQ(clipped.Covered(col, 5), col <= 8) << col;

  // Perspective: a floor reaching behind the camera is drawn where it is in front of the near
  // plane, with the depths of the exact plane.
  View persp = PerspectiveAbove(20.0, 64, 60.0);
  persp.view_from_world = Rigid3d::FromAxisAngle(Vec3(1, 0, 0), 1.2, Vec3::Zero()) *
                          Rigid3d(Eigen::Quaterniond::Identity(), Vec3(0, 0, -20));
  persp.near_mm = 1.0;
  const Mesh floor = Square(-500, 500, -500, 500, 0.0);
  const DepthImage seen = RasteriseDepth(floor, Rigid3d(), persp);
  EXPECT_GT(seen.CoveredCount(), 64u * 10u);
  double worst = 0;
  int holes = 0;
  for (int row = 0; row < 64; ++row)
    for (int col = 0; col < 64; ++col) {
      const double d = RayDepth(persp, col, row, [](const Vec3& p) { return p.z(); });
      if (!seen.Covered(col, row)) {
        // Where the ray meets the floor well inside the clip volume and the square, a hole.
        const Vec3 hit = persp.UnprojectDepth(Vec2(col, row), d);
        holes += d > persp.near_mm * 1.001 && d < persp.far_mm * 0.999 &&
                 std::abs(hit.x()) < 499 && std::abs(hit.y()) < 499;
        continue;
      }
      worst = std::max(worst, std::abs(seen.At(col, row) - d) / d);
    }
  EXPECT_LT(worst, 1e-6);
  EXPECT_EQ(holes, 0);
}

TEST(SoftwareDepth, EmptyMeshBadIndicesAndBadViews) {
  const View view = PixelAlignedView(8, 8);
  EXPECT_EQ(RasteriseDepth(Mesh{}, Rigid3d(), view).CoveredCount(), 0u);
  Mesh bad = Square(0, 1, 0, 1, 0);
  bad.triangles.push_back({0, 1, 7});
  EXPECT_THROW(RasteriseDepth(bad, Rigid3d(), view), InvalidInputError);
  // A square far larger than the view (corners a million pixels out: the 128-bit edge path).
  const DepthImage huge = RasteriseDepth(Square(-1e6, 1e6, -1e6, 1e6, 3.0), Rigid3d(), view);
  EXPECT_EQ(huge.CoveredCount(), 64u);
  EXPECT_FLOAT_EQ(huge.At(3, 5), 47.0f);
  View zero = view;
  zero.width_px = 0;
  EXPECT_THROW(RasteriseDepth(Square(0, 1, 0, 1, 0), Rigid3d(), zero), InvalidInputError);
}

// The rasteriser draws what Mesa's llvmpipe draws through the EGL renderer: the same pixels
// (but for rare ones on the silhouette, where the GPU's snapped vertices decide) with depths
// equal to the float interpolation's rounding, in both projections, for a tilted, offset cap.
TEST(SoftwareDepthOnGpu, DrawsWhatTheEglRendererDraws) {
  EglContextOptions surfaceless;
  surfaceless.platform = EglPlatform::kSurfaceless;
  EglContext context(surfaceless);
  DepthRenderer renderer(context);
  const Mesh cap = SphereCapMesh();
  const Rigid3d world_from_mesh =
      Rigid3d::FromAxisAngle(Vec3(0.3, 1, 0), 0.2, Vec3(3.0, -2.0, 1.5));
  Aabb box = CapBox();
  box.min += Vec3(3, -2, 1.5);
  box.max += Vec3(3, -2, 1.5);
  const View ortho = OrthographicViewAlong(box, Vec3(0.1, 0.05, -1), 256, 1.0);
  for (const View& view : {ortho, PerspectiveAbove(70.0, 256, 40.0)}) {
    const DepthImage gpu = renderer.Render(cap, world_from_mesh, view);
    const DepthImage cpu = RasteriseDepth(cap, world_from_mesh, view);
    size_t both = 0, one = 0;
    double worst = 0;
    for (int row = 0; row < view.height_px; ++row)
      for (int col = 0; col < view.width_px; ++col) {
        if (gpu.Covered(col, row) != cpu.Covered(col, row)) {
          ++one;
          continue;
        }
        if (!gpu.Covered(col, row)) continue;
        ++both;
        worst = std::max(worst, std::abs(double(gpu.At(col, row)) - cpu.At(col, row)));
      }
    EXPECT_GT(both, 20000u);
    EXPECT_LE(one, both / 500) << "projection " << static_cast<int>(view.projection);
    // llvmpipe interpolates in float (its own analytic tests allow 1e-4 mm): a few ulps here.
    EXPECT_LT(worst, 1e-4) << "projection " << static_cast<int>(view.projection);
    std::printf("projection %d: %zu pixels both, %zu one, largest difference %.3g mm\n",
                static_cast<int>(view.projection), both, one, worst);
  }
}

}  // namespace
}  // namespace lensqc::render
