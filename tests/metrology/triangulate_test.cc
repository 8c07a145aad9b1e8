#include "metrology/triangulate.h"

#include <gtest/gtest.h>

#include <functional>

#include "common/analytic_surfaces.h"
#include "core/errors.h"
#include "metrology/synthetic_measurement.h"
#include "test_util.h"

namespace lensqc::metrology {
namespace {

const testing::SphereSurface& Sphere() {
  static const testing::SphereSurface sphere(88.33, 40.0);
  return sphere;
}

PointSet OnSphere(const std::vector<Vec2>& xy) {
  PointSet set;
  for (const Vec2& p : xy) set.points.push_back(Sphere().Evaluate(p).position);
  return set;
}

std::vector<Vec2> Raster(double step, double radius, const std::function<bool(const Vec2&)>& keep) {
  std::vector<Vec2> xy;
  const int m = static_cast<int>(radius / step);
  for (int j = -m; j <= m; ++j)
    for (int i = -m; i <= m; ++i) {
      const Vec2 p(i * step, j * step);
      if (p.norm() <= radius && keep(p)) xy.push_back(p);
    }
  return xy;
}

// Checks shared by every case: winding, no triangle whose centroid lies where `outside` says, no
// edge longer than 4.5 steps (3 times the local spacing, which reaches 1.5 steps on a ragged
// rim). Returns the projected (xy) area.
double CheckMesh(const Mesh& mesh,
                 const TriangulationReport& report,
                 double spacing,
                 const std::function<bool(const Vec2&)>& outside) {
  double area = 0, longest = 0;
  size_t bad = 0;
  for (const auto& t : mesh.triangles) {
    const Vec3 &a = mesh.vertices[t[0]], &b = mesh.vertices[t[1]], &c = mesh.vertices[t[2]];
    const Vec3 n = (b - a).cross(c - a);
    EXPECT_GT(n.dot(report.plane_normal), 0.0);  // counter-clockwise from the +normal side
    area += 0.5 * n.z();
    const Vec2 g = ((a + b + c) / 3.0).head<2>();
    if (outside(g)) ++bad;
    longest = std::max({longest, (a - b).norm(), (b - c).norm(), (c - a).norm()});
  }
  EXPECT_EQ(bad, 0u) << "triangles outside the sampled region";
  EXPECT_LE(longest, 4.5 * spacing);
  EXPECT_GT(report.plane_normal.z(), 0.99);
  return area;
}

TEST(Triangulate, RasterInACircularAperture) {
  const double r = 30.0;
  const PointSet set = OnSphere(Raster(1.0, r, [](const Vec2&) { return true; }));
  TriangulationReport report;
  const Mesh mesh = Triangulate(set, {}, &report);
  EXPECT_EQ(mesh.vertices, set.points);  // same points, same indices
  const double area =
      CheckMesh(mesh, report, 1.0, [&](const Vec2& g) { return g.norm() > r + 0.01; });
  // The raster's staircase outline lies within one step of the circle.
  EXPECT_GT(area, M_PI * (r - 1) * (r - 1));
  EXPECT_LT(area, M_PI * r * r);
  EXPECT_GT(report.removed_from_hull, 0u);  // hull slivers across the staircase corners
  EXPECT_EQ(report.removed_in_gaps, 0u);
  EXPECT_NEAR(report.median_spacing_mm, 1.0, 5e-3);  // 3D chords on the sphere
  // Every point is used.
  std::vector<int> used(set.size(), 0);
  for (const auto& t : mesh.triangles)
    for (uint32_t i : t) used[i] = 1;
  EXPECT_EQ(std::count(used.begin(), used.end(), 0), 0);
}

TEST(Triangulate, SpiralAndScatteredPoints) {
  const double r = 30.0;
  MeasurementSpec spec;
  spec.pattern = ScanPattern::kSpiral;
  spec.spiral_spacing_mm = 0.8;
  spec.probe_radius_mm = 0;
  const SyntheticMeasurement spiral = GenerateMeasurement(Sphere(), spec);
  TriangulationReport report;
  Mesh mesh = Triangulate(spiral.centres, {}, &report);
  double area = CheckMesh(mesh, report, 0.8, [&](const Vec2& g) { return g.norm() > r + 0.01; });
  EXPECT_GT(area, M_PI * (r - 0.8) * (r - 0.8));

  // Scattered: a jittered 1 mm grid (uniform +-0.4 mm), as a scanner's irregular sampling.
  std::mt19937_64 rng = testing::Rng(7);
  std::uniform_real_distribution<double> jitter(-0.4, 0.4);
  std::vector<Vec2> xy;
  for (const Vec2& p : Raster(1.0, r + 2, [](const Vec2&) { return true; })) {
    const Vec2 q = p + Vec2(jitter(rng), jitter(rng));
    if (q.norm() <= r) xy.push_back(q);
  }
  mesh = Triangulate(OnSphere(xy), {}, &report);
  area = CheckMesh(mesh, report, 1.0, [&](const Vec2& g) { return g.norm() > r + 0.01; });
  EXPECT_GT(area, M_PI * (r - 1.5) * (r - 1.5));
  EXPECT_EQ(report.removed_in_gaps, 0u);  // no interior triangle mistaken for a gap
}

TEST(Triangulate, AnnulusHoleAndConcaveNotchGetNoSlivers) {
  // Annulus 10 < r < 30 mm: nothing may bridge the central hole.
  const PointSet ring = OnSphere(Raster(1.0, 30.0, [](const Vec2& p) { return p.norm() >= 10.0; }));
  TriangulationReport report;
  Mesh mesh = Triangulate(ring, {}, &report);
  double area = CheckMesh(mesh, report, 1.0,
                          [](const Vec2& g) { return g.norm() < 9.5 || g.norm() > 30.01; });
  EXPECT_GT(area, M_PI * (29.0 * 29.0 - 11.0 * 11.0));  // staircase rims lose up to a step
  EXPECT_LT(area, M_PI * (30.0 * 30.0 - 10.0 * 10.0));
  EXPECT_GT(report.removed_in_gaps, 0u);
  // Without interior gap removal the hole stays bridged (the hull peeling cannot reach it).
  TriangulationOptions keep;
  keep.remove_interior_gaps = false;
  mesh = Triangulate(ring, keep, &report);
  EXPECT_GT(mesh.Area(), M_PI * 850.0);

  // A slot 8 mm wide from the centre to the rim (a concave notch in the outline).
  auto in_slot = [](const Vec2& p) { return p.x() > 0.0 && std::abs(p.y()) < 4.0; };
  const PointSet notched = OnSphere(Raster(1.0, 30.0, [&](const Vec2& p) { return !in_slot(p); }));
  mesh = Triangulate(notched, {}, &report);
  area = CheckMesh(mesh, report, 1.0, [](const Vec2& g) {
    return g.norm() > 30.01 || (g.x() > 1.0 && std::abs(g.y()) < 3.5);
  });
  EXPECT_GT(area, M_PI * 29.0 * 29.0 - 30.0 * 9.0);
}

TEST(Triangulate, TiltedInputKeepsWindingTowardsPlusZ) {
  const PointSet flat = OnSphere(Raster(2.0, 20.0, [](const Vec2&) { return true; }));
  PointSet tilted = flat;
  const Rigid3d pose = Rigid3d::FromAxisAngle(Vec3(1, 2, 0).normalized(), 0.4, Vec3(5, -3, 100));
  for (Vec3& p : tilted.points) p = pose * p;
  TriangulationReport report;
  const Mesh mesh = Triangulate(tilted, {}, &report);
  EXPECT_NEAR(report.plane_normal.dot(pose.rotation * Vec3::UnitZ()), 1.0, 1e-3);
  size_t clockwise = 0;
  for (const auto& t : mesh.triangles) {
    const Vec3 n = (mesh.vertices[t[1]] - mesh.vertices[t[0]])
                       .cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
    if (n.dot(report.plane_normal) <= 0) ++clockwise;
  }
  EXPECT_EQ(clockwise, 0u);
  // Flipped upside down, the plane normal is still oriented to +z of the input frame.
  for (Vec3& p : tilted.points) p = Rigid3d::FromAxisAngle(Vec3::UnitX(), M_PI, Vec3::Zero()) * p;
  Triangulate(tilted, {}, &report);
  EXPECT_GT(report.plane_normal.z(), 0.0);
}

TEST(Triangulate, DuplicatesAreMergedNotLost) {
  PointSet set = OnSphere(Raster(1.0, 5.0, [](const Vec2&) { return true; }));
  set.points.push_back(set.points[3]);
  TriangulationReport report;
  const Mesh mesh = Triangulate(set, {}, &report);
  EXPECT_EQ(report.num_merged, 1u);
  EXPECT_EQ(mesh.NumVertices(), set.size());
}

std::string TriangulateError(const std::vector<Vec3>& points) {
  PointSet set;
  set.points = points;
  try {
    Triangulate(set);
  } catch (const InvalidInputError& e) {
    return e.what();
  }
  return "";
}

TEST(Triangulate, DegenerateInputFailsClearly) {
  EXPECT_NE(TriangulateError({Vec3::Zero(), Vec3::UnitX()}).find("at least 3 points"),
            std::string::npos);
  EXPECT_NE(TriangulateError(std::vector<Vec3>(10, Vec3(1, 2, 3))).find("coincide"),
            std::string::npos);
  std::vector<Vec3> line;
  for (int i = 0; i < 10; ++i) line.emplace_back(1 + i, 2 - i, 3 + 0.5 * i);
  EXPECT_NE(TriangulateError(line).find("on a line"), std::string::npos);
  EXPECT_NE(
      TriangulateError({Vec3::Zero(), Vec3::UnitX(), Vec3(0, std::nan(""), 0)}).find("not finite"),
      std::string::npos);
  TriangulationOptions options;
  options.max_edge_factor = 0.5;
  EXPECT_THROW(options.Validate(), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::metrology
