// Private to nurbs/: the ExactSurface of one OpenCASCADE face. Only a forward declaration of the
// OCCT face type appears here, so that this header pulls in no OCCT header.
#pragma once

#include <memory>
#include <string>

#include "core/exact_surface.h"

class TopoDS_Face;

namespace lensqc::nurbs::internal {

// The ExactSurface of `face` (a copy is kept). `description` ends Describe() ("face 0 of a.step").
// `known_bounds`, if given, are its Bounds() as an earlier MakeFaceSurface of the same face found
// them (the design cache keeps them): taken as they are instead of searched for again.
// Throws InvalidInputError if the face has no surface or a degenerate parameter box.
std::shared_ptr<const ExactSurface> MakeFaceSurface(const TopoDS_Face& face,
                                                    const std::string& description,
                                                    const Aabb* known_bounds = nullptr);

// The face behind a surface made by MakeFaceSurface; nullptr for any other ExactSurface.
const TopoDS_Face* FaceOf(const ExactSurface& surface);

// True if the face is bounded by its parameter box only (a bare, untrimmed surface).
bool HasNaturalBoundary(const ExactSurface& surface);

// Area of the surface's shadow on the xy plane: the midpoint rule over an n x n grid of parameter
// cells, counting the cells whose centre the trim contains (relative error about 1/n at a trim).
double ProjectedAreaXy(const ExactSurface& surface, int n = 256);

}  // namespace lensqc::nurbs::internal
