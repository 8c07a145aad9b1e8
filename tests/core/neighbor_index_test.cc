// The one k-d tree (nanoflann inside): nearest first with index order on ties, inclusive radius,
// the allocation-free nearest used to seed foot points.
#include "core/neighbor_index.h"

#include <gtest/gtest.h>

#include <algorithm>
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
  const NeighborIndex index(pts);
  // The centre (2, 2) has four neighbours at exactly 1: 7, 11, 13, 17.
  const std::vector<uint32_t> near = index.Nearest(pts[12], 5);
  EXPECT_EQ(near, (std::vector<uint32_t>{12, 7, 11, 13, 17}));
  EXPECT_EQ(index.WithinRadius(pts[12], 1.0), (std::vector<uint32_t>{7, 11, 12, 13, 17}));
  EXPECT_EQ(index.Nearest(pts[0], 100).size(), pts.size());  // k beyond the size: all
  EXPECT_TRUE(index.Nearest(pts[0], 0).empty());
}

// The whole set's neighbourhoods at once are each point's Nearest, copies and ties included.
TEST(NeighborIndex, NearestTableIsEveryPointsNearest) {
  std::vector<Vec3> pts = Raster(40, 0.5);
  for (int i = 0; i < 30; ++i) pts.push_back(pts[static_cast<size_t>(i * 37)]);  // copies
  const NeighborIndex index(pts);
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
  EXPECT_EQ(NeighborIndex(std::vector<Vec3>(pts.begin(), pts.begin() + 4)).NearestTable(9).size(),
            16u);  // k beyond the size: all of them, each row
}

}  // namespace
}  // namespace lensqc
