// Triangulating a measured point set (a 2.5D height field over its best-fit plane) for rendering
// and maps. The boundary is cleaned so that concave outlines, notches and holes get no slivers.
#pragma once

#include <cstddef>

#include "core/geometry.h"
#include "core/mesh.h"
#include "core/point_set.h"

namespace lensqc::metrology {

struct TriangulationOptions {
  // A triangle is a gap (not surface) when it has an edge longer than this times the local point
  // spacing (from the density of the 10 nearest neighbours: the step of a raster, the mean
  // spacing of irregular points; median over a vertex and its ring, mean of the edge's ends).
  // 3 keeps every triangle of rasters, spirals and jittered grids (their edges are at most about
  // 2.3 spacings) and removes hull slivers and bridges over gaps of about 3.5 steps or more.
  double max_edge_factor = 3.0;
  // Peeling also removes a boundary triangle whose angle opposite its outer edge exceeds this
  // (nearly collinear boundary points, such as a raster row on the hull of a tilted part).
  double max_boundary_angle_deg = 150.0;
  // Also remove gap triangles that the peeling from the convex hull does not reach (interior
  // holes, such as the centre of an annulus). Off keeps interior gaps bridged.
  bool remove_interior_gaps = true;
  void Validate() const;  // throws InvalidInputError naming the field
};

struct TriangulationReport {
  Vec3 plane_origin = Vec3::Zero();   // centroid of the points, input frame, mm
  Vec3 plane_normal = Vec3::UnitZ();  // best-fit plane normal, oriented to +z of the input frame
  size_t num_points = 0;
  size_t num_merged = 0;          // points at the same plane position as an earlier one: unused
  size_t delaunay_triangles = 0;  // before cleaning
  size_t removed_from_hull = 0;   // peeled from the convex hull inward
  size_t removed_in_gaps = 0;     // interior gap triangles (remove_interior_gaps)
  double median_spacing_mm = 0;   // median nearest-neighbour distance (coincident points aside)
  double seconds = 0;
};

// Delaunay triangulation of the points projected onto their best-fit (PCA) plane. The mesh's
// vertices are the input points, same indices (merged duplicates stay as unreferenced vertices);
// triangles are counter-clockwise seen from the +normal side of the plane, whose normal is
// oriented towards +z of the input frame. Throws InvalidInputError for fewer than 3 points, all
// points equal, or all on a line.
Mesh Triangulate(const PointSet& points,
                 const TriangulationOptions& options = {},
                 TriangulationReport* report = nullptr);

}  // namespace lensqc::metrology
