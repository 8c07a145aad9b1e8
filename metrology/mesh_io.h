// Triangle meshes to and from PLY (ascii and binary), OBJ, STL and OFF, through CGAL's polygon-soup
// I/O. Only vertices and triangles travel: normals and fields of lensqc::Mesh are not written.
#pragma once

#include <filesystem>

#include "core/mesh.h"

namespace lensqc::metrology {

struct MeshWriteOptions {
  bool binary = true;       // PLY and STL: binary (STL binary stores float32); OBJ and OFF are text
  void Validate() const {}  // every combination is valid; kept for the uniform options pattern
};

// Format by extension (.ply, .obj, .stl, .off, any case). Polygons with more than three vertices
// are fan-triangulated; a PLY without faces (a point cloud) gives a mesh without triangles.
// Throws IoError for a missing file or a directory, InvalidInputError for an unknown extension,
// a file CGAL cannot parse, a polygon with fewer than 3 vertices, an out-of-range index or a
// non-finite coordinate.
Mesh ReadMesh(const std::filesystem::path& path);

// Writes atomically (temporary file in the same folder, then rename). Validates the mesh first.
// Throws InvalidInputError (bad mesh, unknown extension), IoError.
void WriteMesh(const Mesh& mesh,
               const std::filesystem::path& path,
               const MeshWriteOptions& options = {});

}  // namespace lensqc::metrology
