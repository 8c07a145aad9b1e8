// k-nearest-neighbour queries over a fixed point array: a k-d tree (nanoflann, inside the .cc),
// or, for a large set seen along z as a surface (a few points over every place of its xy
// extent: a lens scan), a grid of xy columns, several times faster to build and to search. Both
// give the k nearest, the grid with exact ties in index order (the brute force's answer; the
// tree may keep another of equally distant points). The grid is for queries near the points: a
// query far from them (above the surface, or beyond its edge where no point is near) is answered
// right but slowly; AnyWithin answers a query near or far at once.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "core/geometry.h"

namespace lensqc {

// Immutable after construction; every const method is thread-safe. The points are referenced, not
// copied: they must outlive the index.
class NeighborIndex {
 public:
  // From this many points a set that suits the column grid gets one (see the .cc).
  static constexpr size_t kColumnGridFromPoints = 10000;

  explicit NeighborIndex(const std::vector<Vec3>& points,
                         size_t grid_from_points = kColumnGridFromPoints);
  ~NeighborIndex();
  NeighborIndex(const NeighborIndex&) = delete;
  NeighborIndex& operator=(const NeighborIndex&) = delete;

  // Indices of the min(k, size) points nearest to `query`, nearest first (a point of the set
  // queried at its own position comes back first, at distance 0). Ties keep index order.
  // `squared_distances_mm2`, if given, receives their squared distances.
  std::vector<uint32_t> Nearest(const Vec3& query,
                                int k,
                                std::vector<double>* squared_distances_mm2 = nullptr) const;

  // Nearest's answer written to `indices` and `squared_distances_mm2` (room for k each), without
  // allocating; returns how many were written (min(k, size)).
  size_t NearestInto(const Vec3& query, int k, uint32_t* indices,
                     double* squared_distances_mm2) const;

  // For every indexed point i, Nearest(point i, k) at [i * m, (i + 1) * m) of one array, m =
  // min(k, size): the neighbourhoods of a whole set at once, on all cores.
  std::vector<uint32_t> NearestTable(int k) const;

  // The index of a nearest point, without allocating (the hot path of foot-point seeding). Among
  // exactly equidistant points which one comes back is unspecified. Requires a non-empty set.
  uint32_t NearestOne(const Vec3& query) const;

  // Whether a point lies within `radius_mm` of `query` (inclusive, as the squared distances of
  // Nearest compare): a coverage sample's question, answered from the cells around the query
  // alone (a far query's nearest point is not looked for).
  bool AnyWithin(const Vec3& query, double radius_mm) const;

  // Indices of all points within `radius_mm` of `query` (inclusive), in increasing index order;
  // in no particular order with `sorted` false (for a caller that orders them itself).
  std::vector<uint32_t> WithinRadius(const Vec3& query, double radius_mm, bool sorted = true) const;

  size_t size() const;
  bool UsesColumnGrid() const;  // the column grid rather than the k-d tree

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace lensqc
