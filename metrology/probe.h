// Probe-radius compensation. Tactile machines report the centre of the probe ball; the surface
// point it touched lies one ball radius away along the surface normal on the probing side.
#pragma once

#include <vector>

#include "core/geometry.h"
#include "core/point_set.h"
#include "metrology/jet_curvature.h"

namespace lensqc::metrology {

// Unit normals by principal component analysis of each point's k nearest neighbours (the point
// itself included). On a raster use k = 25 (a full 5 x 5 block; k that cuts a ring of equidistant
// neighbours tilts the normal). Near the rim the one-sided patch tilts PCA normals by up to
// ~patch radius / R; JetCurvature's `normals` output is accurate there too. Each is oriented
// so that n . towards >= 0 (the probing side; +z for a lens
// measured from +z). Throws InvalidInputError if k < 3, k > points.size(), `towards` is zero or
// not finite, or a neighbourhood is degenerate (all on one line).
std::vector<Vec3> EstimateNormals(const std::vector<Vec3>& points,
                                  int k,
                                  const Vec3& towards = Vec3::UnitZ());

// Surface points = centre - probe_radius_mm * n, with n the unit normal on the probing side.
// Keeps source lines and path; the result carries the (normalised) normals. Throws
// InvalidInputError if the radius is negative or not finite, the sizes differ, or a normal is
// zero or not finite.
PointSet CompensateProbe(const PointSet& centres,
                         double probe_radius_mm,
                         const std::vector<Vec3>& normals);

// CompensateProbe with the normals of a jet fit to the centres themselves (`jet`: neighbours,
// degree, probing side). The ball centres lie on the offset surface, which shares the surface's
// normals; jet normals stay accurate up to the rim, where PCA normals of a one-sided
// neighbourhood tilt. A radius of 0 returns the centres unchanged (no fit). Throws
// InvalidInputError as CompensateProbe and JetCurvature do.
PointSet CompensateProbeWithJetNormals(const PointSet& centres,
                                       double probe_radius_mm,
                                       const JetOptions& jet);

}  // namespace lensqc::metrology
