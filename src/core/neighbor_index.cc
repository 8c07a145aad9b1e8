#include "core/neighbor_index.h"

#include <algorithm>
#include <cmath>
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

// A uniform grid over the points' xy extent: each cell a column along z holding the points over
// it, in index order. A lens surface seen along its axis (a scanner's raster, a tactile pattern)
// puts a few points in every column, and a query visits the columns around it in rings until no
// unvisited column can hold a point nearer than its k-th: exact, in 3D distance (a column's
// points are no nearer in 3D than in xy). Chosen only where it pays (TryBuild): a set whose
// points crowd a few columns (a vertical wall, both sides of a lens, clusters) keeps the k-d tree.
class ColumnGrid {
 public:
  static std::unique_ptr<ColumnGrid> TryBuild(const std::vector<Vec3>& points) {
    const size_t n = points.size();
    if (n < 2) return nullptr;
    double x0 = points[0].x(), x1 = x0, y0 = points[0].y(), y1 = y0;
    for (const Vec3& p : points) {
      if (!p.allFinite()) return nullptr;
      x0 = std::min(x0, p.x()), x1 = std::max(x1, p.x());
      y0 = std::min(y0, p.y()), y1 = std::max(y1, p.y());
    }
    const double area = (x1 - x0) * (y1 - y0);
    if (!(area > 0)) return nullptr;
    // About 3 points a column where the points lie (a disc fills pi/4 of its box).
    auto grid = std::make_unique<ColumnGrid>();
    grid->h_ = std::sqrt(area * 3.0 / static_cast<double>(n));
    grid->x0_ = x0, grid->y0_ = y0, grid->inv_h_ = 1.0 / grid->h_;
    const double nx = std::floor((x1 - x0) * grid->inv_h_) + 1;
    const double ny = std::floor((y1 - y0) * grid->inv_h_) + 1;
    if (!(nx * ny <= 4.0 * static_cast<double>(n) + 16)) return nullptr;
    grid->nx_ = static_cast<int>(nx), grid->ny_ = static_cast<int>(ny);
    const size_t cells = static_cast<size_t>(grid->nx_) * static_cast<size_t>(grid->ny_);
    grid->start_.assign(cells + 1, 0);
    std::vector<uint32_t> cell_of(n);
    for (size_t i = 0; i < n; ++i) {
      cell_of[i] = grid->CellOf(points[i]);
      ++grid->start_[cell_of[i] + 1];
    }
    // The work of a query is about the points of the 9 columns around it: keep the grid only if
    // a point's own column holds few on average (sum of squared counts / n).
    double seen = 0;
    for (size_t c = 1; c <= cells; ++c) seen += double(grid->start_[c]) * double(grid->start_[c]);
    if (seen > kMaxMeanColumn * static_cast<double>(n)) return nullptr;
    for (size_t c = 0; c < cells; ++c) grid->start_[c + 1] += grid->start_[c];
    grid->ids_.resize(n);
    std::vector<uint32_t> fill(grid->start_.begin(), grid->start_.end() - 1);
    for (size_t i = 0; i < n; ++i) grid->ids_[fill[cell_of[i]]++] = static_cast<uint32_t>(i);
    grid->points_ = &points;
    return grid;
  }

  // The k nearest into `result` (IndexOrderedKnn: the k smallest (distance, index)).
  template <class Result>
  void Nearest(const Vec3& q, Result& result) const {
    const int cx = Column(q.x(), x0_, nx_), cy = Column(q.y(), y0_, ny_);
    // How far q lies outside the grid's box along x and along y (0 inside).
    const double ox = std::max({0.0, x0_ - q.x(), q.x() - (x0_ + nx_ * h_)});
    const double oy = std::max({0.0, y0_ - q.y(), q.y() - (y0_ + ny_ * h_)});
    const std::vector<Vec3>& pts = *points_;
    const auto visit = [&](int i, int j) {
      const size_t c = static_cast<size_t>(j) * static_cast<size_t>(nx_) + static_cast<size_t>(i);
      for (uint32_t k = start_[c]; k < start_[c + 1]; ++k) {
        const uint32_t id = ids_[k];
        const double d2 = (pts[id] - q).squaredNorm();
        if (!result.full() || d2 <= result.worstDist()) result.addPoint(d2, id);
      }
    };
    constexpr double kInf = std::numeric_limits<double>::infinity();
    for (int r = 0;; ++r) {
      const int i0 = cx - r, i1 = cx + r, j0 = cy - r, j1 = cy + r;
      for (int j = std::max(j0, 0); j <= std::min(j1, ny_ - 1); ++j) {
        if (j == j0 || j == j1) {
          for (int i = std::max(i0, 0); i <= std::min(i1, nx_ - 1); ++i) visit(i, j);
        } else {
          if (i0 >= 0) visit(i0, j);
          if (i1 < nx_) visit(i1, j);
        }
      }
      // The nearest any unvisited column can be (squared): the unvisited columns lie in the
      // slabs beyond the sides of the visited block that are not the grid's own edges, each as
      // far as its side across and q's distance outside the box along it (a query beyond the
      // grid stops as soon as the near side is passed, not when the block spans that distance).
      const auto square = [](double v) { return v * v; };
      const double bound = std::min({i0 > 0 ? square(q.x() - (x0_ + i0 * h_)) + square(oy) : kInf,
                                     i1 < nx_ - 1 ? square(x0_ + (i1 + 1) * h_ - q.x()) + square(oy) : kInf,
                                     j0 > 0 ? square(q.y() - (y0_ + j0 * h_)) + square(ox) : kInf,
                                     j1 < ny_ - 1 ? square(y0_ + (j1 + 1) * h_ - q.y()) + square(ox) : kInf});
      if (bound == kInf) return;  // every column visited
      // (1 - 1e-9): the columns' sides and the points' assignment to them round apart by an ulp.
      if (result.full() && bound * (1 - 1e-9) > result.worstDist()) return;
    }
  }

  // Whether a point lies within sqrt(r2) of q (inclusive; the first found ends the search).
  bool Any(const Vec3& q, double radius, double r2) const {
    if (!(q.x() + radius >= x0_ && q.x() - radius <= x0_ + nx_ * h_ && q.y() + radius >= y0_ &&
          q.y() - radius <= y0_ + ny_ * h_))
      return false;  // the query's square misses the grid (or q is not finite)
    return !EachAround(q, radius, [&](uint32_t, double d2) { return !(d2 <= r2); });
  }

  // The points within sqrt(r2) of q (r2 already nudged: <), in no particular order, into `out`.
  void Within(const Vec3& q, double radius, double r2, std::vector<uint32_t>& out) const {
    EachAround(q, radius, [&](uint32_t id, double d2) {
      if (d2 < r2) out.push_back(id);
      return true;
    });
  }

 private:
  static constexpr double kMaxMeanColumn = 12;  // points in a point's own column, on average

  // visit(id, squared distance) for each point of the columns that q +- radius (in x and y)
  // touches, while it returns true; false if a visit stopped it.
  template <class Visit>
  bool EachAround(const Vec3& q, double radius, const Visit& visit) const {
    const int i0 = Column(q.x() - radius, x0_, nx_), i1 = Column(q.x() + radius, x0_, nx_);
    const int j0 = Column(q.y() - radius, y0_, ny_), j1 = Column(q.y() + radius, y0_, ny_);
    const std::vector<Vec3>& pts = *points_;
    for (int j = j0; j <= j1; ++j)
      for (int i = i0; i <= i1; ++i) {
        const size_t c = static_cast<size_t>(j) * static_cast<size_t>(nx_) + static_cast<size_t>(i);
        for (uint32_t k = start_[c]; k < start_[c + 1]; ++k)
          if (!visit(ids_[k], (pts[ids_[k]] - q).squaredNorm())) return false;
      }
    return true;
  }

  // The column index of coordinate v along an axis from v0 with `count` columns, clamped to
  // them in double before the cast (a NaN, an infinity or a far coordinate gives an end column).
  int Column(double v, double v0, int count) const {
    const double t = std::floor((v - v0) * inv_h_);
    if (!(t > 0)) return 0;
    return t >= count - 1 ? count - 1 : static_cast<int>(t);
  }

  uint32_t CellOf(const Vec3& p) const {
    const int i = std::min(static_cast<int>((p.x() - x0_) * inv_h_), nx_ - 1);
    const int j = std::min(static_cast<int>((p.y() - y0_) * inv_h_), ny_ - 1);
    return static_cast<uint32_t>(j) * static_cast<uint32_t>(nx_) + static_cast<uint32_t>(i);
  }

  const std::vector<Vec3>* points_ = nullptr;
  double x0_ = 0, y0_ = 0, h_ = 1, inv_h_ = 1;
  int nx_ = 1, ny_ = 1;
  std::vector<uint32_t> start_;  // column c's points are ids_[start_[c], start_[c + 1])
  std::vector<uint32_t> ids_;
};

struct NeighborIndex::Impl {
  Cloud cloud;
  std::unique_ptr<ColumnGrid> grid;
  std::unique_ptr<Tree> tree;
  Impl(const std::vector<Vec3>& points, size_t grid_from_points) : cloud{&points} {
    if (points.size() >= grid_from_points) grid = ColumnGrid::TryBuild(points);
    if (grid) return;
    tree = std::make_unique<Tree>(3, cloud, nanoflann::KDTreeSingleIndexAdaptorParams(16));
    tree->buildIndex();
  }
};

NeighborIndex::NeighborIndex(const std::vector<Vec3>& points, size_t grid_from_points)
    : impl_(std::make_unique<Impl>(points, grid_from_points)) {}
NeighborIndex::~NeighborIndex() = default;

bool NeighborIndex::UsesColumnGrid() const { return impl_->grid != nullptr; }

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
  if (impl_->grid)
    impl_->grid->Nearest(query, result);
  else
    impl_->tree->findNeighbors(result, query.data(), nanoflann::SearchParams());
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
  if (impl_->grid) {
    IndexOrderedKnn result(1, &index, &d2);
    impl_->grid->Nearest(query, result);
  } else {
    impl_->tree->knnSearch(query.data(), 1, &index, &d2);
  }
  return index;
}

bool NeighborIndex::AnyWithin(const Vec3& query, double radius_mm) const {
  if (size() == 0 || !(radius_mm >= 0)) return false;
  const double r2 = radius_mm * radius_mm;
  if (impl_->grid) return impl_->grid->Any(query, radius_mm * (1.0 + 1e-12), r2);
  uint32_t index = 0;
  double d2 = 0;
  impl_->tree->knnSearch(query.data(), 1, &index, &d2);
  return d2 <= r2;
}

std::vector<uint32_t> NeighborIndex::WithinRadius(const Vec3& query, double radius_mm,
                                                   bool sorted) const {
  // Squared distances compared with <, nudged so that the radius is inclusive (nanoflann's rule).
  const double r2 = radius_mm * radius_mm * (1.0 + 1e-12) + 1e-300;
  std::vector<uint32_t> out;
  if (impl_->grid) {
    impl_->grid->Within(query, radius_mm * (1.0 + 1e-12), r2, out);
    if (sorted) std::sort(out.begin(), out.end());
    return out;
  }
  std::vector<std::pair<uint32_t, double>> matches;
  impl_->tree->radiusSearch(query.data(), r2, matches, nanoflann::SearchParams(32, 0, false));
  out.reserve(matches.size());
  for (const auto& m : matches) out.push_back(m.first);
  if (sorted) std::sort(out.begin(), out.end());
  return out;
}

}  // namespace lensqc
