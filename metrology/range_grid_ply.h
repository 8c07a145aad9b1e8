// Stanford range images: PLY files whose `range_grid` element holds one optional vertex index per
// cell of the scanner's grid (`obj_info num_cols` x `obj_info num_rows`, row-major) and that have
// no faces. The surface is rebuilt from the grid neighbourhood as range-scanning tools (Turk and
// Levoy's zipper) do: each grid quad with four valid corners gives two triangles split along its
// shorter diagonal, a quad with three gives one, and a triangle that spans a depth discontinuity
// (an edge much longer than the grid step: a silhouette, the step to a background surface) is left
// out, so the mesh never bridges what the scanner did not see.
#pragma once

#include <cstddef>
#include <filesystem>

#include "core/geometry.h"
#include "core/mesh.h"

namespace lensqc::metrology {

struct RangeGridOptions {
  // A triangle is a discontinuity when its longest edge exceeds this times the median length of
  // the grid's row and column steps (the scanner's sampling). 4 keeps the quads of surfaces up to
  // about 75 deg from the scanner's line of sight (their steps stretch by 1 / cos) and drops the
  // jumps at silhouettes, which are tens of steps long.
  double max_edge_factor = 4.0;
  // The scanner's side in the scan's frame: triangles are wound counter-clockwise seen from it
  // (the area-weighted mean normal points this way). Cyberware scans look down -z: +z.
  Vec3 towards_scanner = Vec3::UnitZ();
  void Validate() const;  // throws InvalidInputError naming the field
};

struct RangeGridReport {
  int num_cols = 0;                  // grid width from `obj_info num_cols`
  int num_rows = 0;                  // grid height from `obj_info num_rows`
  size_t num_vertices = 0;           // vertex records
  size_t valid_cells = 0;            // grid cells holding a vertex
  double median_step = 0.0;          // median row/column step, in the file's length unit
  size_t triangles = 0;              // triangles kept
  size_t skipped_discontinuity = 0;  // triangles left out for a long edge
  double seconds = 0.0;
};

// Whether `path` is a PLY file whose header declares a `range_grid` element (reads the header
// only). Throws IoError if the file cannot be opened.
bool IsRangeGridPly(const std::filesystem::path& path);

// Reads an ASCII range-grid PLY (vertex x, y, z as the first three float/double properties, other
// vertex properties skipped) into a mesh in the file's frame and length unit. Throws IoError for a
// missing or unreadable file; InvalidInputError "path:line: message" for a binary PLY, a missing
// num_cols/num_rows or range_grid, a grid size that does not match, a bad number, an index out of
// range, or invalid options.
Mesh ReadRangeGridPly(const std::filesystem::path& path,
                      const RangeGridOptions& options = {},
                      RangeGridReport* report = nullptr);

}  // namespace lensqc::metrology
