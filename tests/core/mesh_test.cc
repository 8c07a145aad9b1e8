#include "core/mesh.h"

#include <gtest/gtest.h>

#include "core/errors.h"

namespace lensqc {
namespace {

Mesh UnitSquare() {
  Mesh mesh;
  mesh.vertices = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(1, 1, 0), Vec3(0, 1, 0)};
  mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
  return mesh;
}

TEST(Mesh, AreaBoundsNormals) {
  Mesh mesh = UnitSquare();
  EXPECT_DOUBLE_EQ(mesh.Area(), 1.0);
  EXPECT_DOUBLE_EQ(mesh.Bounds().Diagonal(), std::sqrt(2.0));
  mesh.ComputeVertexNormals();
  for (const Vec3& n : mesh.normals) EXPECT_LT((n - Vec3::UnitZ()).norm(), 1e-12);
}

TEST(Mesh, TransformMovesVerticesAndNormals) {
  Mesh mesh = UnitSquare();
  mesh.ComputeVertexNormals();
  mesh.Transform(Rigid3d::FromAxisAngle(Vec3::UnitX(), M_PI / 2, Vec3(0, 0, 1)));
  EXPECT_LT((mesh.vertices[2] - Vec3(1, 0, 2)).norm(), 1e-12);
  EXPECT_LT((mesh.normals[0] - Vec3(0, -1, 0)).norm(), 1e-12);
}

TEST(Mesh, ValidateRejectsBadIndicesAndFields) {
  Mesh mesh = UnitSquare();
  EXPECT_NO_THROW(mesh.Validate());
  mesh.fields["deviation_um"] = {1.0, 2.0};
  EXPECT_THROW(mesh.Validate(), InvalidInputError);
  mesh.fields.clear();
  mesh.triangles.push_back({0, 1, 9});
  EXPECT_THROW(mesh.Validate(), InvalidInputError);
}

}  // namespace
}  // namespace lensqc
