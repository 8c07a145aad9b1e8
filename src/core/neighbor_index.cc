#include "core/neighbor_index.h"

#include <algorithm>
#include <limits>
#include <nanoflann.hpp>

#include "core/parallel.h"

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

// nanoflann's k-nearest result set, but equal distances kept in index order as they are found
// (its NANOFLANN_FIRST_MATCH rule, which a macro would change for every user of the header): the
// results never depend on how the tree happened to split, with no sort afterwards.
class IndexOrderedKnn {
 public:
  IndexOrderedKnn(size_t capacity, uint32_t* indices, double* d2)
      : indices_(indices), d2_(d2), capacity_(capacity) {
    if (capacity_) d2_[capacity_ - 1] = std::numeric_limits<double>::max();
  }
  size_t size() const { return count_; }
  bool full() const { return count_ == capacity_; }
  double worstDist() const { return d2_[capacity_ - 1]; }
  bool addPoint(double dist, uint32_t index) {
    size_t i = count_;
    for (; i > 0; --i) {
      if (d2_[i - 1] > dist || (d2_[i - 1] == dist && indices_[i - 1] > index)) {
        if (i < capacity_) d2_[i] = d2_[i - 1], indices_[i] = indices_[i - 1];
      } else {
        break;
      }
    }
    if (i < capacity_) d2_[i] = dist, indices_[i] = index;
    if (count_ < capacity_) ++count_;
    return true;
  }

 private:
  uint32_t* indices_;
  double* d2_;
  size_t capacity_, count_ = 0;
};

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
  indices.resize(NearestInto(query, static_cast<int>(n), indices.data(), d2.data()));
  d2.resize(indices.size());
  if (squared_distances_mm2) *squared_distances_mm2 = std::move(d2);
  return indices;
}

size_t NeighborIndex::NearestInto(const Vec3& query, int k, uint32_t* indices,
                                  double* squared_distances_mm2) const {
  const size_t n = std::min<size_t>(static_cast<size_t>(std::max(k, 0)), size());
  if (n == 0) return 0;
  IndexOrderedKnn result(n, indices, squared_distances_mm2);
  impl_->tree.findNeighbors(result, query.data(), nanoflann::SearchParams());
  return result.size();
}

std::vector<uint32_t> NeighborIndex::NearestTable(int k) const {
  const size_t m = std::min<size_t>(static_cast<size_t>(std::max(k, 0)), size());
  const std::vector<Vec3>& points = *impl_->cloud.points;
  std::vector<uint32_t> table(points.size() * m);
  ParallelFor(points.size(), [&](size_t begin, size_t end) {
    std::vector<double> d2(m);
    for (size_t i = begin; i < end; ++i)
      NearestInto(points[i], static_cast<int>(m), &table[i * m], d2.data());
  }, {.chunk = 4096});
  return table;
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
