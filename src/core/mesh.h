// Triangle mesh with optional per-vertex normals and named per-vertex scalar fields
// (deviation_um, mean_sphere_dpt, ...). Plain data: algorithms are free functions elsewhere.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/rigid3.h"

namespace lensqc {

struct Mesh {
  std::vector<Vec3> vertices;                      // mm, in the mesh's own frame
  std::vector<std::array<uint32_t, 3>> triangles;  // counter-clockwise seen from the front side
  std::vector<Vec3> normals;                       // empty, or one unit normal per vertex
  std::map<std::string, std::vector<double>> fields;  // each empty or one value per vertex

  size_t NumVertices() const { return vertices.size(); }
  size_t NumTriangles() const { return triangles.size(); }
  Aabb Bounds() const;
  double Area() const;

  // Area-weighted vertex normals from the triangles' winding (VertexNormals of this mesh).
  void ComputeVertexNormals();
  // Applies b_from_a to vertices and normals (the mesh moves from frame a into frame b).
  void Transform(const Rigid3d& b_from_a);

  // Throws InvalidInputError (naming `what`) on out-of-range indices, non-finite coordinates,
  // or attribute arrays whose size differs from the vertex count.
  void Validate(const std::string& what = "mesh") const;
};

// Area-weighted unit normals of a mesh's vertices from its triangles' winding; (0, 0, 1) at a
// vertex no triangle with an area uses.
std::vector<Vec3> VertexNormals(const Mesh& mesh);

}  // namespace lensqc
