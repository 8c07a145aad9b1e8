// Levels of detail of a triangle mesh by edge collapse (CGAL Surface_mesh_simplification, Lindstrom
// and Turk's memoryless cost and placement): the paper's hierarchy, whose coarse levels make the
// many evaluations of the depth-buffer registration cheap (the render cost is per triangle).
#pragma once

#include <cstddef>
#include <vector>

#include "core/mesh.h"

namespace lensqc::metrology {

struct SimplifyOptions {
  size_t target_triangles =
      5000;               // stop once the mesh has at most about this many triangles (>= 4)
  void Validate() const;  // throws InvalidInputError naming the field
};

struct SimplifyReport {
  size_t input_triangles = 0;    // triangles given
  size_t output_triangles = 0;   // triangles left
  size_t collapsed_edges = 0;    // edge collapses performed
  size_t repaired_vertices = 0;  // vertices duplicated to make the soup a manifold mesh
  double seconds = 0.0;
};

// Decimates `mesh` to about options.target_triangles triangles. The mesh is first made a
// manifold, consistently oriented halfedge mesh (non-manifold vertices duplicated, degenerate and
// duplicate triangles removed); the result keeps the input's orientation (its area-weighted mean
// normal). A mesh already at or below the target comes back unchanged (only unreferenced
// vertices removed). Normals and fields are not carried. Throws InvalidInputError for an invalid
// mesh (Mesh::Validate), a mesh without triangles, or invalid options.
Mesh Simplify(const Mesh& mesh, const SimplifyOptions& options, SimplifyReport* report = nullptr);

// Levels of detail coarse to fine: one decimated mesh per entry of `target_triangles` (any order;
// returned ascending; a target at or above the input's count gives the input itself). Each level
// is decimated from the next finer one (cheaper than from the input each time).
std::vector<Mesh> SimplifyLevels(const Mesh& mesh, std::vector<size_t> target_triangles);

}  // namespace lensqc::metrology
