#include "core/mesh.h"

#include "core/errors.h"
#include "core/log.h"

namespace lensqc {

Aabb Mesh::Bounds() const {
  Aabb box;
  for (const Vec3& v : vertices) box.Extend(v);
  return box;
}

double Mesh::Area() const {
  double area = 0.0;
  for (const auto& t : triangles)
    area += 0.5 * (vertices[t[1]] - vertices[t[0]]).cross(vertices[t[2]] - vertices[t[0]]).norm();
  return area;
}

std::vector<Vec3> VertexNormals(const Mesh& mesh) {
  std::vector<Vec3> normals(mesh.vertices.size(), Vec3::Zero());
  for (const auto& t : mesh.triangles) {
    const Vec3 n = (mesh.vertices[t[1]] - mesh.vertices[t[0]])
                       .cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
    for (uint32_t i : t) normals[i] += n;  // |n| = 2 * area: area weighting
  }
  for (Vec3& n : normals) {
    const double len = n.norm();
    n = len > 0 ? Vec3(n / len) : Vec3(0, 0, 1);
  }
  return normals;
}

void Mesh::ComputeVertexNormals() { normals = VertexNormals(*this); }

void Mesh::Transform(const Rigid3d& b_from_a) {
  for (Vec3& v : vertices) v = b_from_a * v;
  for (Vec3& n : normals) n = b_from_a.rotation * n;
}

void Mesh::Validate(const std::string& what) const {
  for (size_t i = 0; i < vertices.size(); ++i)
    if (!vertices[i].allFinite()) throw InvalidInputError(Str(what, ": vertex ", i, " is not finite"));
  for (size_t i = 0; i < triangles.size(); ++i)
    for (uint32_t idx : triangles[i])
      if (idx >= vertices.size())
        throw InvalidInputError(Str(what, ": triangle ", i, " refers to vertex ", idx, " of ",
                                    vertices.size()));
  if (!normals.empty() && normals.size() != vertices.size())
    throw InvalidInputError(Str(what, ": ", normals.size(), " normals for ", vertices.size(),
                                " vertices"));
  for (const auto& [name, values] : fields)
    if (!values.empty() && values.size() != vertices.size())
      throw InvalidInputError(Str(what, ": field '", name, "' has ", values.size(),
                                  " values for ", vertices.size(), " vertices"));
}

}  // namespace lensqc
