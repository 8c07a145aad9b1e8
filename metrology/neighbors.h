// k-nearest-neighbour queries over a fixed point array (a k-d tree; nanoflann stays in the .cc).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "core/geometry.h"

namespace lensqc::metrology {

// Immutable after construction; every const method is thread-safe. The points are referenced, not
// copied: they must outlive the index.
class NeighborIndex {
 public:
  explicit NeighborIndex(const std::vector<Vec3>& points);
  ~NeighborIndex();
  NeighborIndex(const NeighborIndex&) = delete;
  NeighborIndex& operator=(const NeighborIndex&) = delete;

  // Indices of the min(k, size) points nearest to `query`, nearest first (a point of the set
  // queried at its own position comes back first, at distance 0). Ties keep index order.
  // `squared_distances_mm2`, if given, receives their squared distances.
  std::vector<uint32_t> Nearest(const Vec3& query,
                                int k,
                                std::vector<double>* squared_distances_mm2 = nullptr) const;

  // Indices of all points within `radius_mm` of `query` (inclusive), in increasing index order.
  std::vector<uint32_t> WithinRadius(const Vec3& query, double radius_mm) const;

  size_t size() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Runs body(begin, end) over [0, n) split into contiguous chunks on up to `max_threads` threads
// (0: one per hardware thread; never more than one per 256 items). Each index is handled by
// exactly one call, so results written per index do not depend on the thread count. An exception
// thrown by a chunk is rethrown (the first one) after all have joined.
void ParallelFor(size_t n, const std::function<void(size_t, size_t)>& body, size_t max_threads = 0);

}  // namespace lensqc::metrology
