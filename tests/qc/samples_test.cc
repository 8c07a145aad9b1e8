// The committed samples themselves: each reads, triangulates without a triangle outside its clear
// aperture (checked in the design frame through the sample's true transform), and its truth file
// agrees with the measurement.
#include <gtest/gtest.h>

#include <fstream>
#include <nlohmann/json.hpp>

#include "metrology/point_set_io.h"
#include "metrology/triangulate.h"
#include "test_util.h"

namespace lensqc {
namespace {

class Samples : public ::testing::TestWithParam<std::string> {};

TEST_P(Samples, TriangulationStaysInsideTheClearAperture) {
  const auto dir = testing::SourceDir() / "samples" / GetParam();
  std::ifstream in(dir / "truth.json");
  ASSERT_TRUE(in) << dir;
  const nlohmann::json truth = nlohmann::json::parse(in);
  Mat4 m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = truth["design_from_measurement"][r][c].get<double>();
  const Rigid3d design_from_measurement = Rigid3d::FromMatrix4(m);
  // Ball centres sit one probe radius along the surface normal from the touched point, so their
  // xy reach at most that radius beyond the aperture of the touched points.
  const double aperture_r = 0.5 * truth["measurement"]["aperture_diameter_mm"].get<double>() +
                            truth["measurement"]["probe_radius_mm"].get<double>();
  const PointSet points = metrology::ReadPointSet(dir / "measured.xyz");
  EXPECT_EQ(points.size(), truth["measurement"]["points"].get<size_t>());
  const Mesh mesh = metrology::Triangulate(points);
  ASSERT_GT(mesh.NumTriangles(), points.size());  // about two per point
  double worst = 0;
  for (const auto& t : mesh.triangles) {
    const Vec3 centroid =
        (mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]]) / 3.0;
    worst = std::max(worst, (design_from_measurement * centroid).head<2>().norm());
  }
  EXPECT_LE(worst, aperture_r) << "a triangle's centroid lies " << worst - aperture_r
                               << " mm outside the aperture";
}

INSTANTIATE_TEST_SUITE_P(Committed, Samples,
                         ::testing::Values("pal", "pal-40k", "toric", "asphere", "sphere", "lens"),
                         [](const auto& info) {
                           std::string n = info.param;
                           for (char& c : n) c = c == '-' ? '_' : c;
                           return n;
                         });

}  // namespace
}  // namespace lensqc
