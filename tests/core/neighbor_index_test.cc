// The neighbour index, as a k-d tree (nanoflann inside) and as a grid of xy columns: nearest
// first with index order on ties, inclusive radius, the allocation-free nearest used to seed foot
// points; the two structures give the same answers.
#include "core/neighbor_index.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <random>

#include "test_util.h"

namespace lensqc {
namespace {

std::vector<Vec3> Raster(int n, double step) {
  std::vector<Vec3> p;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) p.emplace_back(i * step, j * step, 0.0);
  return p;
}

TEST(NeighborIndex, NearestMatchesBruteForce) {
  auto rng = testing::Rng(3);
  std::uniform_real_distribution<double> u(-5, 5);
  std::vector<Vec3> pts(2000);
  for (Vec3& p : pts) p = Vec3(u(rng), u(rng), u(rng));
  const NeighborIndex index(pts);
  EXPECT_EQ(index.size(), pts.size());
  for (int q = 0; q < 50; ++q) {
    const Vec3 query(u(rng), u(rng), u(rng));
    std::vector<double> d2;
    const std::vector<uint32_t> got = index.Nearest(query, 7, &d2);
    std::vector<uint32_t> all(pts.size());
    for (uint32_t i = 0; i < all.size(); ++i) all[i] = i;
    std::sort(all.begin(), all.end(), [&](uint32_t a, uint32_t b) {
      return (pts[a] - query).squaredNorm() < (pts[b] - query).squaredNorm();
    });
    ASSERT_EQ(got.size(), 7u);
    for (int k = 0; k < 7; ++k) {
      EXPECT_EQ(got[k], all[k]);
      EXPECT_DOUBLE_EQ(d2[k], (pts[all[k]] - query).squaredNorm());
    }
    EXPECT_EQ(index.NearestOne(query), all[0]);
  }
}

TEST(NeighborIndex, TiesComeInIndexOrderAndTheRadiusIsInclusive) {
  const std::vector<Vec3> pts = Raster(5, 1.0);
  for (const size_t grid_from : {size_t{0}, SIZE_MAX}) {
    const NeighborIndex index(pts, grid_from);
    EXPECT_EQ(index.UsesColumnGrid(), grid_from == 0);
    // The centre (2, 2) has four neighbours at exactly 1: 7, 11, 13, 17.
    const std::vector<uint32_t> near = index.Nearest(pts[12], 5);
    EXPECT_EQ(near, (std::vector<uint32_t>{12, 7, 11, 13, 17}));
    EXPECT_EQ(index.WithinRadius(pts[12], 1.0), (std::vector<uint32_t>{7, 11, 12, 13, 17}));
    EXPECT_EQ(index.Nearest(pts[0], 100).size(), pts.size());  // k beyond the size: all
    EXPECT_TRUE(index.Nearest(pts[0], 0).empty());
  }
}

// The whole set's neighbourhoods at once are each point's Nearest, copies and ties included.
TEST(NeighborIndex, NearestTableIsEveryPointsNearest) {
  std::vector<Vec3> pts = Raster(40, 0.5);
  for (int i = 0; i < 30; ++i) pts.push_back(pts[static_cast<size_t>(i * 37)]);  // copies
  for (const size_t grid_from : {size_t{0}, SIZE_MAX}) {
    const NeighborIndex index(pts, grid_from);
    const std::vector<uint32_t> table = index.NearestTable(9);
    ASSERT_EQ(table.size(), pts.size() * 9);
    std::vector<uint32_t> into(9);
    std::vector<double> d2(9), d2_nearest;
    for (size_t i = 0; i < pts.size(); ++i) {
      const std::vector<uint32_t> one = index.Nearest(pts[i], 9, &d2_nearest);
      EXPECT_EQ(std::vector<uint32_t>(table.begin() + static_cast<long>(i * 9),
                                      table.begin() + static_cast<long>(i * 9 + 9)),
                one)
          << "point " << i;
      ASSERT_EQ(index.NearestInto(pts[i], 9, into.data(), d2.data()), 9u);
      EXPECT_EQ(into, one);
      EXPECT_EQ(d2, d2_nearest);
    }
  }
  EXPECT_EQ(NeighborIndex(std::vector<Vec3>(pts.begin(), pts.begin() + 4)).NearestTable(9).size(),
            16u);  // k beyond the size: all of them, each row
}

// A lens-like surface (a sag over a disc, random xy) with copies: the column grid is chosen and
// its nearest, nearest-one and radius answers are the brute force's (ties in index order), also
// for queries off the surface and outside the grid; the k-d tree gives the same.
TEST(NeighborIndex, ColumnGridAnswersAreTheBruteForcesAndTheTrees) {
  auto rng = testing::Rng(9);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Vec3> pts;
  while (pts.size() < 3000) {
    const double x = 30 * u(rng), y = 30 * u(rng);
    if (x * x + y * y <= 900) pts.emplace_back(x, y, (x * x + y * y) / 200.0);
  }
  for (int i = 0; i < 40; ++i) pts.push_back(pts[static_cast<size_t>(i * 53)]);  // copies
  const NeighborIndex grid(pts, 0), tree(pts, SIZE_MAX);
  ASSERT_TRUE(grid.UsesColumnGrid());
  ASSERT_FALSE(tree.UsesColumnGrid());
  std::vector<Vec3> queries(pts.begin(), pts.begin() + 100);
  for (int q = 0; q < 100; ++q) queries.emplace_back(40 * u(rng), 40 * u(rng), 10 * u(rng));
  queries.emplace_back(200.0, -150.0, 3.0);  // far outside the grid
  for (const Vec3& q : queries) {
    std::vector<uint32_t> all(pts.size());
    for (uint32_t i = 0; i < all.size(); ++i) all[i] = i;
    std::stable_sort(all.begin(), all.end(), [&](uint32_t a, uint32_t b) {
      return (pts[a] - q).squaredNorm() < (pts[b] - q).squaredNorm();
    });
    const std::vector<uint32_t> expected(all.begin(), all.begin() + 9);
    std::vector<double> d2;
    EXPECT_EQ(grid.Nearest(q, 9, &d2), expected);
    EXPECT_EQ(tree.Nearest(q, 9), expected);
    for (int k = 0; k < 9; ++k) EXPECT_EQ(d2[k], (pts[expected[k]] - q).squaredNorm());
    EXPECT_EQ(grid.NearestOne(q), all[0]);
    const double r = 2.5;
    std::vector<uint32_t> within;
    for (uint32_t i = 0; i < pts.size(); ++i)
      if ((pts[i] - q).norm() <= r) within.push_back(i);
    EXPECT_EQ(grid.WithinRadius(q, r), within);
    EXPECT_EQ(tree.WithinRadius(q, r), within);
    EXPECT_EQ(grid.AnyWithin(q, r), !within.empty());
    EXPECT_EQ(tree.AnyWithin(q, r), !within.empty());
    const double nearest = std::sqrt(d2[0]) * (1 + 1e-12);  // just reaching the nearest point
    EXPECT_TRUE(grid.AnyWithin(q, nearest) && tree.AnyWithin(q, nearest));
    if (d2[0] > 0) {
      EXPECT_FALSE(grid.AnyWithin(q, 0.999 * std::sqrt(d2[0])));
    }
  }
  EXPECT_EQ(grid.NearestTable(9), tree.NearestTable(9));
  EXPECT_EQ(grid.WithinRadius(Vec3(0, 0, 0), 1e9).size(), pts.size());  // beyond any column index
  EXPECT_EQ(grid.Nearest(Vec3(1e300, -1e300, 0), 3), tree.Nearest(Vec3(1e300, -1e300, 0), 3));
  EXPECT_EQ(grid.Nearest(pts[0], 5000).size(), pts.size());  // k beyond the size: all
}

// Sets that crowd a few columns keep the k-d tree: a vertical wall (no xy area), both sides of a
// lens over each other at a 1000-to-1 density, one dense cluster beside sparse points.
TEST(NeighborIndex, SetsThatCrowdAFewColumnsKeepTheTree) {
  std::vector<Vec3> wall;
  for (int i = 0; i < 2000; ++i) wall.emplace_back(1.0, 0.0, 0.01 * i);
  EXPECT_FALSE(NeighborIndex(wall, 0).UsesColumnGrid());
  std::vector<Vec3> cluster = Raster(10, 1.0);
  for (int i = 0; i < 5000; ++i) cluster.emplace_back(1e-4 * (i % 70), 1e-4 * (i / 70), 0.0);
  EXPECT_FALSE(NeighborIndex(cluster, 0).UsesColumnGrid());
  EXPECT_TRUE(NeighborIndex(Raster(100, 0.1), 0).UsesColumnGrid());
  EXPECT_FALSE(NeighborIndex(Raster(99, 0.1)).UsesColumnGrid());  // below the default size
}

}  // namespace
}  // namespace lensqc
