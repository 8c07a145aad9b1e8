// Levels of detail of an exact surface: the one loop that tessellates a list of chords.
#pragma once

#include <vector>

#include "core/exact_surface.h"

namespace lensqc {

// One tessellation per chord, in the order given: the depth-buffer levels pair each chord with
// the viewport of the same index (by convention coarse first). TessellatePyramid
// (core/exact_surface.h) is the same with the chords sorted coarse first. Where `make` is given
// (one flag per chord), a chord whose flag is false is not tessellated: its entry has the
// requested chord and an empty mesh.
std::vector<Tessellation> TessellateLevels(const ExactSurface& surface,
                                           const std::vector<double>& chords_mm,
                                           const std::vector<bool>& make = {});

}  // namespace lensqc
