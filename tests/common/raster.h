// A regular raster of xy points in a disc: the fixture of the coverage, outlier and plausibility
// tests (the points a tactile machine lays out over a lens).
#pragma once

#include <cmath>
#include <vector>

#include "core/geometry.h"

namespace lensqc::testing {

// A raster (1 mm steps by default) inside a disc of `diameter_mm` about `centre`, optionally
// only where keep(x, y).
template <typename Keep>
std::vector<Vec2> Raster(double diameter_mm, Vec2 centre, Keep keep, double step_mm = 1.0) {
  std::vector<Vec2> xy;
  const int n = static_cast<int>(std::floor(0.5 * diameter_mm / step_mm));
  for (int j = -n; j <= n; ++j)
    for (int i = -n; i <= n; ++i) {
      const Vec2 p(i * step_mm, j * step_mm);
      if (p.norm() <= 0.5 * diameter_mm && keep(p.x(), p.y())) xy.push_back(centre + p);
    }
  return xy;
}
inline std::vector<Vec2> Raster(double diameter_mm) {
  return Raster(diameter_mm, Vec2::Zero(), [](double, double) { return true; });
}

}  // namespace lensqc::testing
