#include "core/exact_surface.h"

#include <algorithm>

#include "core/tessellation.h"

namespace lensqc {

std::vector<FootPoint> ExactSurface::ProjectAll(const std::vector<Vec3>& queries) const {
  std::vector<FootPoint> out(queries.size());
  // Queries usually come in scan order: the previous foot point is an excellent seed.
  for (size_t i = 0; i < queries.size(); ++i) {
    if (i > 0 && out[i - 1].converged && (queries[i] - queries[i - 1]).norm() < 2.0)
      out[i] = Project(queries[i], &out[i - 1].uv);
    else
      out[i] = Project(queries[i]);
  }
  return out;
}

std::vector<Tessellation> TessellateLevels(const ExactSurface& surface,
                                           const std::vector<double>& chords_mm,
                                           const std::vector<bool>& make) {
  std::vector<Tessellation> levels;
  levels.reserve(chords_mm.size());
  for (size_t k = 0; k < chords_mm.size(); ++k) {
    if (k < make.size() && !make[k]) {
      levels.emplace_back().requested_chord_mm = chords_mm[k];
      continue;
    }
    levels.push_back(surface.Tessellate(chords_mm[k]));
  }
  return levels;
}

std::vector<Tessellation> TessellatePyramid(const ExactSurface& surface,
                                            const std::vector<double>& chords_mm) {
  std::vector<double> sorted = chords_mm;
  std::sort(sorted.begin(), sorted.end(), std::greater<double>());  // coarse first
  return TessellateLevels(surface, sorted);
}

}  // namespace lensqc
