// Private to nurbs/: the ExactSurface of one OpenCASCADE face. Only a forward declaration of the
// OCCT face type appears here, so that this header pulls in no OCCT header.
#pragma once

#include <memory>
#include <optional>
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

// The true area, the area-weighted centroid and the xy-projected area (of |n_z| dA) of an
// untrimmed, non-rational B-spline face made by MakeFaceSurface, by Gauss-Legendre quadrature over
// its knot spans (clipped to its parameter box) with lensqc's own span polynomials: what BRepGProp's area and centroid and
// ProjectedAreaXy measure, in a third of their time (pal's 72 x 72 spans: 4 against 12.5 ms),
// and closer to the exact figures than GProp's default rule (its adaptive integration to 1e-13
// agrees with this to 6e-14 where its default is 6e-9 off). nullopt for any other surface.
struct FaceIntegrals {
  double area_mm2 = 0;
  Vec3 centroid = Vec3::Zero();
  double projected_area_xy_mm2 = 0;
};
std::optional<FaceIntegrals> NaturalSplineIntegrals(const ExactSurface& surface);

}  // namespace lensqc::nurbs::internal
