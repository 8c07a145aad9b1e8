// A lab sag grid (DCS surface file, core/sag_grid.h) as an exact design surface: the bicubic
// B-spline that interpolates the grid's known nodes.
//
// - Interpolation: a "complete" cubic spline in x and in y with knots at the grid nodes (C2), the
//   end slopes (and corner twists) from one-sided four-point differences of the grid, so the error
//   against a smooth surface is O(h^4) up to the edges. The parameters are the design (x, y) in mm.
// - Unknown nodes ('?'): a B-spline needs a full rectangle of values, and inventing values would
//   pass them off as the design. The surface covers the LARGEST RECTANGLE OF KNOWN NODES (ties:
//   the one nearest the grid centre); known nodes outside it are not used, and the count is said.
//   At least 4 x 4 known nodes are needed, at most 2001 a side.
#pragma once

#include <cstddef>
#include <memory>
#include <string>

#include "core/exact_surface.h"
#include "core/sag_grid.h"
#include "nurbs/design.h"

namespace lensqc::nurbs {

// Which part of the grid the surface interpolates.
struct SagGridCoverage {
  int first_column = 0, last_column = 0;  // inclusive, grid columns (0 = -x edge)
  int first_row = 0, last_row = 0;        // inclusive, grid rows (0 = +y edge)
  size_t nodes_used = 0;                  // known nodes inside the rectangle (all of them)
  size_t nodes_known = 0;                 // known nodes of the whole grid
};

// The interpolating surface (an ExactSurface like a STEP face: WriteDesign can write it).
// `description` ends Describe(). Throws InvalidInputError (naming `description`) if the grid is
// invalid, no 4 x 4 rectangle of known nodes exists, or it is wider than 2001 nodes.
std::shared_ptr<const ExactSurface> MakeSagGridSurface(const SagGrid& grid,
                                                       const std::string& description,
                                                       SagGridCoverage* coverage = nullptr);

// Reads a .sdf file as a Design (what ReadDesign does for that extension): format "SDF", unit
// "mm", one face, the selection rule saying which nodes were interpolated. Throws IoError or
// InvalidInputError as ReadSagGrid and MakeSagGridSurface.
Design ReadSagGridDesign(const std::filesystem::path& path);

}  // namespace lensqc::nurbs
