// Thinning a large point set for a stage whose result does not need every point: every k-th
// point, k the smallest stride that leaves at most `max_points` (0 keeps all). A stride, not a
// random draw: the same points on every run, spread over the set as it was measured.
#pragma once

#include <cstddef>
#include <vector>

#include "core/geometry.h"

namespace lensqc::registration {

// The smallest stride k >= 1 that leaves at most max_points of `count` items (every k-th); 1 when
// they are not more than max_points, or max_points is 0.
inline size_t ThinningStride(size_t count, size_t max_points) {
  return max_points > 0 && count > max_points ? (count + max_points - 1) / max_points : 1;
}

// Every k-th point of `points` when there are more than max_points (k >= 2); empty (use `points`
// as they are) otherwise. *stride, when given, receives k (1 when nothing is thinned).
inline std::vector<Vec3> ThinByStride(const std::vector<Vec3>& points,
                                      size_t max_points,
                                      size_t* stride = nullptr) {
  std::vector<Vec3> thinned;
  const size_t k = ThinningStride(points.size(), max_points);
  if (k > 1) {
    thinned.reserve(points.size() / k + 1);
    for (size_t i = 0; i < points.size(); i += k) thinned.push_back(points[i]);
  }
  if (stride != nullptr) *stride = k;
  return thinned;
}

}  // namespace lensqc::registration
