// Principal curvatures of a sampled surface by local polynomial (jet) fitting in the Monge frame
// (Cazals and Pouget), over each point's k nearest neighbours. Feed SurfacePower through
// core/power.h PowerFromCurvature.
#pragma once

#include <cstdint>
#include <vector>

#include "core/exact_surface.h"
#include "core/geometry.h"

namespace lensqc::metrology {

struct JetOptions {
  // Neighbours per fit, the point itself included. 25 is a full 5 x 5 block of a raster: a
  // symmetric patch of radius about 2.5 spacings (24 would cut the ring of 4 corner neighbours
  // and bias the fit towards a false cylinder of ~0.01 D), about 4x the 6 coefficients of a
  // quadric to average probe noise, while the quadric's bias on a lens (R >= 50 mm) stays below
  // 1e-3 relative at 1 mm spacing.
  int k = 25;
  int fitting_degree = 2;        // degree d of the fitted jet, 1..4; needs k >= (d+1)(d+2)/2
  int monge_degree = 2;          // degree of the Monge form; 2 gives curvatures; 2 <= monge <= d
  Vec3 towards = Vec3::UnitZ();  // the measured side: normals are oriented so that n . towards > 0
  int threads = 0;               // 0: one per hardware thread; results do not depend on it
  // > 0: fit over the points within this radius of the point (mm), at least k (the k nearest
  // where fewer lie within it), so the fit's physical size does not depend on the point density.
  double radius_mm = 0.0;
  // Cap of a radius neighbourhood (>= k): beyond it an even subsample in distance order, which
  // still spans the whole radius.
  int max_points = 400;
  void Validate() const;         // throws InvalidInputError naming the field
};

// Curvature at every point (at the foot of the point on its fitted jet), with the sign convention
// of core/exact_surface.h: positive where the surface is convex seen from the normal oriented
// towards `towards`; k1 >= k2, dir1/dir2 their unit tangent directions. `normals`, if given,
// receives the oriented unit jet normals. A point whose neighbourhood spans no plane (its
// neighbours all coincide or lie on one line) has no fit: its curvature fields and normal are NaN.
// Throws InvalidInputError for invalid options or fewer than k points.
std::vector<SurfaceCurvature> JetCurvature(const std::vector<Vec3>& points,
                                           const JetOptions& options = {},
                                           std::vector<Vec3>* normals = nullptr);

// The same at the points listed in `at` only (neighbourhoods from all `points`); the results
// (and `normals`) follow the order of `at`. Throws InvalidInputError for an index out of range.
std::vector<SurfaceCurvature> JetCurvatureAt(const std::vector<Vec3>& points,
                                             const std::vector<uint32_t>& at,
                                             const JetOptions& options = {},
                                             std::vector<Vec3>* normals = nullptr);

// The same jets fitted to `points` (first) and to `paired` (second), a set matching `points`
// index by index (e.g. the design points under measured ones), over the SAME neighbourhoods,
// chosen on `points`: like compared with like, one neighbour search for both. Throws as
// JetCurvatureAt does, and for a paired set of another size or with a non-finite point.
struct PairedJets {
  std::vector<SurfaceCurvature> first, second;  // in the order of `at`
};
PairedJets JetCurvatureAtPaired(const std::vector<Vec3>& points,
                                const std::vector<Vec3>& paired,
                                const std::vector<uint32_t>& at,
                                const JetOptions& options = {});

}  // namespace lensqc::metrology
