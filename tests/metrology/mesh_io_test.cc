#include "metrology/mesh_io.h"

#include <gtest/gtest.h>

#include <fstream>

#include "common/analytic_surfaces.h"
#include "core/errors.h"
#include "test_util.h"

namespace lensqc::metrology {
namespace {

namespace fs = std::filesystem;

Mesh SphereCap() {
  const testing::SphereSurface sphere(88.33, 10.0);
  Mesh mesh = sphere.Tessellate(0.01).mesh;
  mesh.normals.clear();
  // Coordinates that are not exact in float, to see what each format keeps.
  for (Vec3& v : mesh.vertices) v += Vec3(1.0 / 3.0, -2.0 / 7.0, 0.1);
  return mesh;
}

// Same triangles, vertex by vertex (all four writers keep the vertex order and the winding).
void ExpectSameMesh(const Mesh& a, const Mesh& b, double tol_mm) {
  ASSERT_EQ(a.NumVertices(), b.NumVertices());
  ASSERT_EQ(a.NumTriangles(), b.NumTriangles());
  double worst = 0;
  for (size_t i = 0; i < a.NumVertices(); ++i)
    worst = std::max(worst, (a.vertices[i] - b.vertices[i]).norm());
  EXPECT_LE(worst, tol_mm);
  EXPECT_EQ(a.triangles, b.triangles);
}

TEST(MeshIo, RoundTripsAllFormats) {
  const fs::path dir = testing::ScratchDir();
  const Mesh mesh = SphereCap();
  ASSERT_GT(mesh.NumTriangles(), 100u);
  struct Case {
    const char* name;
    bool binary;
    double tol_mm;
  };
  // Binary STL stores float32: about 1e-7 relative of the 10 mm coordinates.
  for (const Case c : {Case{"a.ply", false, 1e-12}, Case{"b.ply", true, 0.0},
                       Case{"c.obj", false, 1e-12}, Case{"d.off", false, 1e-12}}) {
    SCOPED_TRACE(c.name);
    MeshWriteOptions options;
    options.binary = c.binary;
    WriteMesh(mesh, dir / c.name, options);
    ExpectSameMesh(mesh, ReadMesh(dir / c.name), c.tol_mm);
  }
  // STL repeats the vertices per facet (the reader merges them in its own order), binary STL
  // stores float32: compare the triangles' corners.
  for (const bool binary : {false, true}) {
    SCOPED_TRACE(binary ? "binary stl" : "ascii stl");
    MeshWriteOptions options;
    options.binary = binary;
    WriteMesh(mesh, dir / "f.stl", options);
    const Mesh stl = ReadMesh(dir / "f.stl");
    ASSERT_EQ(stl.NumTriangles(), mesh.NumTriangles());
    double worst = 0;
    for (size_t t = 0; t < mesh.NumTriangles(); ++t)
      for (int k = 0; k < 3; ++k)
        worst = std::max(
            worst,
            (stl.vertices[stl.triangles[t][k]] - mesh.vertices[mesh.triangles[t][k]]).norm());
    EXPECT_LT(worst, binary ? 2e-6 : 1e-12);
  }
  // Atomic writes leave no temporary files behind.
  for (const auto& entry : fs::directory_iterator(dir))
    EXPECT_EQ(entry.path().filename().string().find(".tmp"), std::string::npos) << entry.path();
}

TEST(MeshIo, PolygonsAreFanTriangulated) {
  const fs::path dir = testing::ScratchDir();
  std::ofstream(dir / "q.obj") << "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\nv 2 1 0\n"
                               << "f 1 2 3 4\nf 2 5 6 3\n";
  const Mesh mesh = ReadMesh(dir / "q.obj");
  ASSERT_EQ(mesh.NumTriangles(), 4u);
  EXPECT_EQ(mesh.triangles[0], (std::array<uint32_t, 3>{0, 1, 2}));
  EXPECT_EQ(mesh.triangles[1], (std::array<uint32_t, 3>{0, 2, 3}));
  EXPECT_DOUBLE_EQ(mesh.Area(), 2.0);
  std::ofstream(dir / "p.off") << "OFF\n5 1 0\n0 0 0\n1 0 0\n2 1 0\n1 2 0\n0 1 0\n5 0 1 2 3 4\n";
  EXPECT_EQ(ReadMesh(dir / "p.off").NumTriangles(), 3u);
}

TEST(MeshIo, PointCloudPlyHasNoTriangles) {
  const fs::path dir = testing::ScratchDir();
  std::ofstream(dir / "c.ply")
      << "ply\nformat ascii 1.0\nelement vertex 3\nproperty double x\n"
      << "property double y\nproperty double z\nend_header\n0 0 0\n1 0 0\n0 1 2\n";
  const Mesh mesh = ReadMesh(dir / "c.ply");
  EXPECT_EQ(mesh.NumVertices(), 3u);
  EXPECT_EQ(mesh.NumTriangles(), 0u);
  EXPECT_EQ(mesh.vertices[2], Vec3(0, 1, 2));
}

TEST(MeshIo, Errors) {
  const fs::path dir = testing::ScratchDir();
  EXPECT_THROW(ReadMesh(dir / "missing.ply"), IoError);
  fs::create_directories(dir / "d.obj");
  EXPECT_THROW(ReadMesh(dir / "d.obj"), IoError);
  std::ofstream(dir / "x.vrml") << "x";
  EXPECT_THROW(ReadMesh(dir / "x.vrml"), InvalidInputError);
  std::ofstream(dir / "e.off");
  EXPECT_THROW(ReadMesh(dir / "e.off"), InvalidInputError);
  std::ofstream(dir / "g.ply") << "this is not a ply file\n";
  EXPECT_THROW(ReadMesh(dir / "g.ply"), InvalidInputError);
  std::ofstream(dir / "g.off") << "OFF\n4 2 0\n0 0 0\n1 0 0\n";  // truncated
  EXPECT_THROW(ReadMesh(dir / "g.off"), InvalidInputError);
  std::ofstream(dir / "i.obj") << "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 9\n";  // index out of range
  EXPECT_THROW(ReadMesh(dir / "i.obj"), InvalidInputError);
  // Writing: invalid mesh, unknown extension, missing folder.
  Mesh bad;
  bad.vertices = {Vec3::Zero(), Vec3::UnitX(), Vec3::UnitY()};
  bad.triangles = {{0, 1, 5}};
  EXPECT_THROW(WriteMesh(bad, dir / "bad.ply"), InvalidInputError);
  bad.triangles = {{0, 1, 2}};
  EXPECT_THROW(WriteMesh(bad, dir / "bad.xyz"), InvalidInputError);
  EXPECT_THROW(WriteMesh(bad, dir / "no" / "such" / "folder.ply"), IoError);
  EXPECT_FALSE(fs::exists(dir / "bad.ply"));
}

}  // namespace
}  // namespace lensqc::metrology
