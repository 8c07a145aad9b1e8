// Symmetries of a design: rigid motions that carry the design's face onto itself. A motion the
// design is invariant under cannot be seen in any measurement of it, so what changes along it is
// "not applicable" to the design (a sphere's axis and decentration, an asphere's axis, a torus's
// slide along its weaker meridian), and among poses that differ by such a motion a fixture, when
// there is one, decides which is the made lens's (a toric's half turn about z).
//
// The test is geometric, from the design alone (never from its family name): sample points of the
// face within a radius of the design axis are moved by the motion and projected back onto the
// face; the motion is a symmetry when every moved sample lies on the face within a tolerance.
#pragma once

#include "core/exact_surface.h"
#include "core/rigid3.h"

namespace lensqc::qc {

struct SymmetryTestOptions {
  double radius_mm = 25.0;     // samples within this distance of the design axis (x, y)
  double tolerance_um = 0.5;   // largest distance of a moved sample from the face for a symmetry
  int rings = 6;               // sample rings (radius_mm / rings apart), plus the centre
  int per_ring = 24;           // samples on the outer ring (inner rings proportionally fewer)
};

// The largest distance (um) of the face's samples moved by `motion` (design frame) from the
// face, over the samples whose moved image projects inside the face. NaN when fewer than half of
// the samples can be compared (the motion carries the face off itself).
double SymmetryDefectUm(const ExactSurface& design, const Rigid3d& motion,
                        const SymmetryTestOptions& options = {});

// True when the design is its own image under a half turn about the design's z axis (a toric,
// a sphere, an asphere; not a progressive).
bool HasHalfTurnSymmetry(const ExactSurface& design, const SymmetryTestOptions& options = {});

// True when the motion along a pose direction (omega, t) -- a left increment of a pose, rotation
// about the design origin -- leaves the design on itself: the direction is scaled so that no
// sample moves by more than 2 mm (a motion that is no symmetry then moves the face off itself by
// microns even where the data determine it only weakly), and that motion is tested with
// SymmetryDefectUm.
bool IsSymmetryDirection(const ExactSurface& design, const Vec3& omega, const Vec3& t,
                         const SymmetryTestOptions& options = {});

}  // namespace lensqc::qc
