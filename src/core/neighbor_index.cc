#include "core/neighbor_index.h"

#include <algorithm>
#include <nanoflann.hpp>

namespace lensqc {
namespace {

// nanoflann's dataset adaptor over a std::vector<Vec3>.
struct Cloud {
  const std::vector<Vec3>* points;
  size_t kdtree_get_point_count() const { return points->size(); }
  double kdtree_get_pt(size_t i, size_t dim) const { return (*points)[i][static_cast<int>(dim)]; }
  template <class Box>
  bool kdtree_get_bbox(Box&) const {
    return false;
  }
};

using Tree = nanoflann::
    KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Cloud>, Cloud, 3, uint32_t>;

}  // namespace

struct NeighborIndex::Impl {
  Cloud cloud;
  Tree tree;
  explicit Impl(const std::vector<Vec3>& points)
      : cloud{&points}, tree(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(16)) {
    tree.buildIndex();
  }
};

NeighborIndex::NeighborIndex(const std::vector<Vec3>& points)
    : impl_(std::make_unique<Impl>(points)) {}
NeighborIndex::~NeighborIndex() = default;

size_t NeighborIndex::size() const { return impl_->cloud.points->size(); }

std::vector<uint32_t> NeighborIndex::Nearest(const Vec3& query,
                                             int k,
                                             std::vector<double>* squared_distances_mm2) const {
  const size_t n = std::min<size_t>(static_cast<size_t>(std::max(k, 0)), size());
  std::vector<uint32_t> indices(n);
  std::vector<double> d2(n);
  if (n > 0) {
    nanoflann::KNNResultSet<double, uint32_t> result(n);
    result.init(indices.data(), d2.data());
    impl_->tree.findNeighbors(result, query.data(), nanoflann::SearchParams());
    // Equal distances (duplicates, raster symmetry) come back in tree order: make it index order
    // so that results never depend on how the tree happened to split.
    std::vector<size_t> order(n);
    for (size_t i = 0; i < n; ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) {
      return d2[a] < d2[b] || (d2[a] == d2[b] && indices[a] < indices[b]);
    });
    std::vector<uint32_t> sorted_idx(n);
    std::vector<double> sorted_d2(n);
    for (size_t i = 0; i < n; ++i) {
      sorted_idx[i] = indices[order[i]];
      sorted_d2[i] = d2[order[i]];
    }
    indices.swap(sorted_idx);
    d2.swap(sorted_d2);
  }
  if (squared_distances_mm2) *squared_distances_mm2 = std::move(d2);
  return indices;
}

uint32_t NeighborIndex::NearestOne(const Vec3& query) const {
  uint32_t index = 0;
  double d2 = 0;
  impl_->tree.knnSearch(query.data(), 1, &index, &d2);
  return index;
}

std::vector<uint32_t> NeighborIndex::WithinRadius(const Vec3& query, double radius_mm,
                                                   bool sorted) const {
  std::vector<std::pair<uint32_t, double>> matches;
  // nanoflann compares squared distances with <; nudge so that the radius is inclusive.
  const double r2 = radius_mm * radius_mm * (1.0 + 1e-12) + 1e-300;
  impl_->tree.radiusSearch(query.data(), r2, matches, nanoflann::SearchParams(32, 0, false));
  std::vector<uint32_t> out;
  out.reserve(matches.size());
  for (const auto& m : matches) out.push_back(m.first);
  if (sorted) std::sort(out.begin(), out.end());
  return out;
}

}  // namespace lensqc
