// Jet fitting (Cazals and Pouget, "Estimating differential quantities using polynomial fitting of
// osculating jets", 2005), as CGAL's Monge_via_jet_fitting computes it, written over Eigen: the
// same PCA frame centred on the patch's first point, the same preconditioned monomial basis and
// the same Weingarten map, but the small least-squares system solved by its normal equations
// (pivoted Householder QR where they are not well conditioned) instead of a Jacobi SVD, and
// monomials by products instead of std::pow. On a check's 2 800-point lens this stage ran three
// fits per point (probe normals, measured and design power) and was its largest cost; the
// results agree with CGAL's to rounding (tests/metrology/jet_curvature_test.cc).
#include "metrology/jet_curvature.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <cmath>
#include <limits>
#include <memory>
#include <mutex>
#include <tuple>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"

namespace lensqc::metrology {
namespace {

__extension__ typedef unsigned __int128 DistanceKey;  // GCC's 128-bit integer (a sort key)

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// All NaN: no fit at this point (callers test std::isfinite(mean)).
SurfaceCurvature NotFitted() {
  SurfaceCurvature c;
  c.k1 = c.k2 = c.mean = c.gaussian = kNaN;
  c.dir1 = c.dir2 = Vec3::Constant(kNaN);
  return c;
}

// The second-order Monge form of a patch: the unit normal and the principal curvatures (with
// respect to that normal, positive where the surface bends towards it) and their unit directions.
struct MongeForm {
  Vec3 normal;
  double k_max = 0, k_min = 0;
  Vec3 d_max, d_min;
};

// The fitting frame: the patch's principal axes (z along the least variance, right-handed). False
// when the patch spans no plane: all points coincide or lie on one line (repeated points, a scan
// line); a jet fit there has no answer.
bool PcaFrame(const std::vector<Vec3>& patch, Eigen::Matrix3d& axes) {
  Vec3 mean = Vec3::Zero();
  for (const Vec3& p : patch) mean += p;
  mean /= static_cast<double>(patch.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const Vec3& p : patch) cov += (p - mean) * (p - mean).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);  // ascending eigenvalues
  const Vec3 ev = eig.eigenvalues();
  if (!(ev(2) > 0) || !(ev(1) > 1e-12 * ev(2))) return false;
  axes.col(0) = eig.eigenvectors().col(2);
  axes.col(2) = eig.eigenvectors().col(0);
  axes.col(1) = axes.col(2).cross(axes.col(0));
  return true;
}

// The preconditioned monomials u^i v^j / (i! j!) of total degree <= `degree`, in the jet's order.
template <typename Row>
void Monomials(double u, double v, int degree, Row&& row) {
  const double u_pow[5] = {1, u, u * u, u * u * u, u * u * u * u};
  const double v_pow[5] = {1, v, v * v, v * v * v, v * v * v * v};
  static constexpr double kFactorial[5] = {1, 1, 2, 6, 24};
  for (int k = 0; k <= degree; ++k)
    for (int i = 0; i <= k; ++i)
      row(k * (k + 1) / 2 + i) = u_pow[k - i] * v_pow[i] / (kFactorial[k - i] * kFactorial[i]);
}

constexpr int kMaxTerms = 15;  // degree 4
using TermVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxTerms, 1>;
using TermMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxTerms, kMaxTerms>;

// The jet's coefficients (of the preconditioned monomials) by the normal equations, summed row by
// row on the stack: with monomials of order one the system's condition number is that of the
// monomials squared (1e2-1e4 for the degrees used), a loss of at most 8 of 16 digits, and three
// to five times faster than a QR of the n x terms matrix, which is the fallback where the
// factorisation is not clearly positive definite (a patch near a conic, too few distinct points).
bool SolveJetByNormalEquations(const std::vector<Vec3>& local, double precond, int degree,
                               TermVector& a) {
  const int terms = (degree + 1) * (degree + 2) / 2;
  TermMatrix ata = TermMatrix::Zero(terms, terms);
  TermVector atz = TermVector::Zero(terms), phi(terms);
  for (const Vec3& q : local) {
    Monomials(q.x() / precond, q.y() / precond, degree, [&](int j) -> double& { return phi(j); });
    for (int c = 0; c < terms; ++c) {  // the lower triangle (what the LLT reads)
      for (int r = c; r < terms; ++r) ata(r, c) += phi(r) * phi(c);
      atz(c) += q.z() * phi(c);
    }
  }
  const Eigen::LLT<TermMatrix, Eigen::Lower> llt(ata);
  if (llt.info() != Eigen::Success) return false;
  const auto diagonal = llt.matrixLLT().diagonal();
  // Cholesky pivots (squared diagonal) spread beyond 1e6 (a condition number of that order, some
  // 1e-10 of relative error in the solution): let the pivoted QR judge.
  if (!(diagonal.minCoeff() > 1e-3 * diagonal.maxCoeff())) return false;
  a = llt.solve(atz);
  return a.allFinite();
}

// Fits the degree-d jet z = sum A_ij x^i y^j / (i! j!) to the patch in its PCA frame, origin at
// the patch's first point, and returns its Monge form at the origin (world directions).
MongeForm FitMonge(const std::vector<Vec3>& patch, const Eigen::Matrix3d& axes, int degree) {
  const size_t n = patch.size();
  const int terms = (degree + 1) * (degree + 2) / 2;
  thread_local std::vector<Vec3> local;  // the patch in the PCA frame (scratch of this thread)
  local.resize(n);
  double sum_abs = 0;
  for (size_t r = 0; r < n; ++r) {
    local[r] = axes.transpose() * (patch[r] - patch[0]);
    sum_abs += std::abs(local[r].x()) + std::abs(local[r].y());
  }
  // Preconditioning as CGAL's: coordinates divided by the mean of |x| and |y|, so the monomials
  // of every degree are of order one.
  const double precond = sum_abs / (2.0 * n);
  TermVector a(terms);
  if (!SolveJetByNormalEquations(local, precond, degree, a)) {
    Eigen::MatrixXd m(n, terms);
    Eigen::VectorXd z(n);
    for (size_t r = 0; r < n; ++r) {
      Monomials(local[r].x() / precond, local[r].y() / precond, degree,
                [&](int j) -> double& { return m(static_cast<Eigen::Index>(r), j); });
      z(static_cast<Eigen::Index>(r)) = local[r].z();
    }
    a = m.colPivHouseholderQr().solve(z);
  }
  for (int k = 0, at = 0; k <= degree; ++k)
    for (int i = 0; i <= k; ++i) a(at++) /= std::pow(precond, k);
  // Tangents Xu = (1, 0, a1), Xv = (0, 1, a2), normal Xu x Xv; second fundamental form
  // (a3, a4, a5) / |normal|. In the orthonormal tangent basis (Y, Z) (Gram-Schmidt of Xu, Xv)
  // the Weingarten map is symmetric: P^T II P with P the basis change.
  const Vec3 xu(1, 0, a(1)), xv(0, 1, a(2));
  const Vec3 normal = Vec3(-a(1), -a(2), 1).normalized();
  const double w = std::sqrt(1 + a(1) * a(1) + a(2) * a(2));
  Eigen::Matrix2d second;
  second << a(3), a(4), a(4), a(5);
  second /= w;
  const double norm_xu = xu.norm();
  const Vec3 z_raw = xv - xu.dot(xv) / (norm_xu * norm_xu) * xu;
  const double norm_z = z_raw.norm();
  Eigen::Matrix2d p;
  p << 1 / norm_xu, -xu.dot(xv) / (norm_xu * norm_xu * norm_z), 0, 1 / norm_z;
  const Vec3 y_axis = xu / norm_xu, z_axis = z_raw / norm_z;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(p.transpose() * second * p);
  MongeForm f;
  f.k_min = eig.eigenvalues()(0);
  f.k_max = eig.eigenvalues()(1);
  f.d_min = axes * (eig.eigenvectors()(0, 0) * y_axis + eig.eigenvectors()(1, 0) * z_axis);
  f.d_max = axes * (eig.eigenvectors()(0, 1) * y_axis + eig.eigenvectors()(1, 1) * z_axis);
  f.normal = axes * normal;
  return f;
}

}  // namespace

void JetOptions::Validate() const {
  if (fitting_degree < 1 || fitting_degree > 4)
    throw InvalidInputError(Str("JetOptions.fitting_degree must be in 1..4, got ", fitting_degree));
  if (monge_degree < 2 || monge_degree > fitting_degree)
    throw InvalidInputError(Str("JetOptions.monge_degree must be in 2..fitting_degree (",
                                fitting_degree, "), got ", monge_degree));
  const int needed = (fitting_degree + 1) * (fitting_degree + 2) / 2;
  if (k < needed)
    throw InvalidInputError(Str("JetOptions.k must be >= (d+1)(d+2)/2 = ", needed,
                                " for fitting_degree ", fitting_degree, ", got ", k));
  if (!towards.allFinite() || towards.norm() == 0)
    throw InvalidInputError("JetOptions.towards must be a finite non-zero direction");
  if (threads < 0) throw InvalidInputError(Str("JetOptions.threads must be >= 0, got ", threads));
  if (!(radius_mm >= 0 && std::isfinite(radius_mm)))
    throw InvalidInputError(Str("JetOptions.radius_mm must be >= 0, got ", radius_mm));
  if (max_points < k)
    throw InvalidInputError(Str("JetOptions.max_points must be >= k = ", k, ", got ", max_points));
}

std::vector<SurfaceCurvature> JetCurvature(const std::vector<Vec3>& points,
                                           const JetOptions& options,
                                           std::vector<Vec3>* normals) {
  std::vector<uint32_t> all(points.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<uint32_t>(i);
  return JetCurvatureAt(points, all, options, normals);
}

namespace {

void RequireJetInputs(const std::vector<Vec3>& points,
                      const std::vector<uint32_t>& at,
                      const JetOptions& options) {
  options.Validate();
  for (uint32_t i : at)
    if (i >= points.size())
      throw InvalidInputError(Str("JetCurvatureAt: index ", i, " of ", points.size(), " points"));
  if (points.size() < static_cast<size_t>(options.k))
    throw InvalidInputError(
        Str("JetCurvature: ", points.size(), " points, fewer than k = ", options.k));
  for (size_t i = 0; i < points.size(); ++i)
    if (!points[i].allFinite())
      throw InvalidInputError(Str("JetCurvature: point ", i, " is not finite"));
}

// The neighbourhood of point i, nearest first (CGAL fits around the first point of the range).
// With a radius, every point within it (at least k, at most max_points); otherwise the k nearest.
class Neighbourhoods {
 public:
  Neighbourhoods(const std::vector<Vec3>& points, const JetOptions& options)
      : points_(points), options_(options) {
    if (options_.radius_mm > 0) ThinIfDense();
  }

  // The neighbourhood of point i. `by_distance` is the caller's scratch, one per thread: the
  // object itself is shared read-only.
  std::vector<uint32_t> Of(size_t i, std::vector<DistanceKey>& by_distance) const {
    std::vector<uint32_t> chosen;
    if (options_.radius_mm > 0) {
      if (thinned_index_) {
        chosen = thinned_index_->WithinRadius(points_[i], options_.radius_mm, false);
        for (uint32_t& j : chosen) j = thinned_[j];
      } else {
        chosen = Full().WithinRadius(points_[i], options_.radius_mm, false);
      }
    }
    if (chosen.size() < static_cast<size_t>(options_.k))
      return Full().Nearest(points_[i], options_.k);  // sparse: the k nearest
    // Every point within the radius, nearest first; more than max_points: an even subsample in
    // distance order, so the fit still spans the whole radius (its physical size, and so its
    // smoothing, must not shrink as the density grows). (squared distance, index) packed in one
    // integer: the bits of a non-negative double order as its value does, so the keys sort as
    // the pairs would, distance first, ties by index. From the thinned points, point i itself
    // leads (the fit's origin) whether or not it was kept.
    by_distance.clear();
    for (uint32_t j : chosen) {
      if (thinned_index_ && j == i) continue;
      const double d2 = (points_[j] - points_[i]).squaredNorm();
      uint64_t bits;
      std::memcpy(&bits, &d2, sizeof bits);
      by_distance.push_back((static_cast<DistanceKey>(bits) << 32) | j);
    }
    if (thinned_index_) by_distance.push_back(static_cast<DistanceKey>(i));  // distance 0: first
    std::sort(by_distance.begin(), by_distance.end());
    const size_t cap = static_cast<size_t>(std::max(options_.k, options_.max_points));
    const size_t m = by_distance.size(), keep = std::min(m, cap);
    chosen.clear();
    for (size_t q = 0; q < keep; ++q)
      chosen.push_back(static_cast<uint32_t>(by_distance[q * m / keep] & 0xffffffffu));
    return chosen;
  }

 private:
  // A radius holding many times max_points (a scanner's million points put some 7 000 in a
  // 2.5 mm radius, to be sorted and cut to 150 at every fit): the radius neighbourhoods are drawn
  // from one point per cube of a side that leaves about 4 * max_points within the radius (the
  // first point of each, in index order), the same even subsample in distance order of a sparser
  // but as even a set. Thinned when the occupied cubes hold more than 2 points on average (the
  // radius then about 8 * max_points); tactile densities are left as they are.
  void ThinIfDense() {
    const size_t cap = static_cast<size_t>(std::max(options_.k, options_.max_points));
    if (points_.size() <= 8 * cap) return;
    const double side = options_.radius_mm * std::sqrt(M_PI / (4.0 * static_cast<double>(cap)));
    struct Keyed {
      int32_t x, y, z;
      uint32_t i;
      bool operator<(const Keyed& o) const {
        return std::tie(x, y, z, i) < std::tie(o.x, o.y, o.z, o.i);
      }
      bool SameCube(const Keyed& o) const { return x == o.x && y == o.y && z == o.z; }
    };
    std::vector<Keyed> keyed(points_.size());
    ParallelFor(points_.size(), [&](size_t begin, size_t end) {
      for (size_t i = begin; i < end; ++i) {
        const Vec3 c = (points_[i] / side).array().floor();
        keyed[i] = {static_cast<int32_t>(c.x()), static_cast<int32_t>(c.y()),
                    static_cast<int32_t>(c.z()), static_cast<uint32_t>(i)};
      }
    }, {.min_items_per_thread = 16384});
    ParallelSort(keyed);  // a total order (the index breaks ties): std::sort's answer
    std::vector<uint32_t> first;
    for (size_t q = 0; q < keyed.size(); ++q)
      if (q == 0 || !keyed[q].SameCube(keyed[q - 1])) first.push_back(keyed[q].i);
    if (points_.size() <= 2 * first.size()) return;
    thinned_ = std::move(first);
    std::sort(thinned_.begin(), thinned_.end());
    thinned_points_.reserve(thinned_.size());
    for (uint32_t i : thinned_) thinned_points_.push_back(points_[i]);
    thinned_index_ = std::make_unique<NeighborIndex>(thinned_points_);
    LogDebug("jet neighbourhoods of radius ", options_.radius_mm, " mm drawn from one point in ",
             side, " mm cubes: ", thinned_.size(), " of ", points_.size());
  }

  // The index of every point: built here unless thinned, then only if a sparse place asks for it.
  const NeighborIndex& Full() const {
    std::call_once(full_once_, [this] {
      if (!index_) index_ = std::make_unique<NeighborIndex>(points_);
    });
    return *index_;
  }

  const std::vector<Vec3>& points_;
  const JetOptions& options_;
  mutable std::once_flag full_once_;
  mutable std::unique_ptr<NeighborIndex> index_;
  std::vector<uint32_t> thinned_;       // the kept points' indices, in order
  std::vector<Vec3> thinned_points_;
  std::unique_ptr<NeighborIndex> thinned_index_;
};

// The jet of `points` over the neighbourhood `chosen` of point i (its origin), curvature in
// lensqc's sign convention; `normal` receives the oriented unit normal (NaN without a fit).
SurfaceCurvature FitJet(const std::vector<Vec3>& points,
                        const std::vector<uint32_t>& chosen,
                        size_t i,
                        const Vec3& towards,
                        int fitting_degree,
                        std::vector<Vec3>& patch,
                        Vec3& normal) {
  patch.clear();
  for (uint32_t j : chosen) patch.push_back(points[j]);
  patch.front() = points[i];  // the fit's origin
  Eigen::Matrix3d axes;
  if (!PcaFrame(patch, axes)) {
    normal = Vec3::Constant(kNaN);
    return NotFitted();
  }
  const MongeForm monge = FitMonge(patch, axes, fitting_degree);
  // Monge form: z = (k1 x^2 + k2 y^2)/2 + ... over (d1, d2, n), n of arbitrary sign. With n
  // turned towards the measured side (s = +-1), heights along it are s z; lensqc counts convex
  // (centre of curvature on the -normal side, z' = -x^2/2R) as positive: kappa = -s k.
  Vec3 n = monge.normal;
  const double s = n.dot(towards) >= 0 ? 1.0 : -1.0;
  n *= s;
  const double c1 = -s * monge.k_max;
  const double c2 = -s * monge.k_min;
  const Vec3 d1 = monge.d_max.normalized();
  const Vec3 d2 = monge.d_min.normalized();
  SurfaceCurvature c;
  if (c1 >= c2) {
    c.k1 = c1, c.k2 = c2, c.dir1 = d1, c.dir2 = d2;
  } else {
    c.k1 = c2, c.k2 = c1, c.dir1 = d2, c.dir2 = d1;
  }
  c.mean = 0.5 * (c.k1 + c.k2);
  c.gaussian = c.k1 * c.k2;
  c.umbilic = std::abs(c.k1 - c.k2) <= 1e-12;
  normal = n.normalized();
  return c;
}

// The jets at `at` over neighbourhoods chosen on `points`: fitted to `points` into `first` (and
// their normals into `normals`, when given), and to `paired` into `second`, when given.
void FitJetsAt(const std::vector<Vec3>& points,
               const std::vector<Vec3>* paired,
               const std::vector<uint32_t>& at,
               const JetOptions& options,
               std::vector<SurfaceCurvature>& first,
               std::vector<SurfaceCurvature>* second,
               std::vector<Vec3>* normals) {
  const Neighbourhoods neighbourhoods(points, options);
  const Vec3 towards = options.towards.normalized();
  first.assign(at.size(), {});
  if (second) second->assign(at.size(), {});
  if (normals) normals->assign(at.size(), Vec3::UnitZ());
  const auto fit_range = [&](size_t begin, size_t end) {
    std::vector<Vec3> patch;
    patch.reserve(static_cast<size_t>(options.k));
    std::vector<DistanceKey> by_distance;
    Vec3 n;
    for (size_t a = begin; a < end; ++a) {
      const std::vector<uint32_t> chosen = neighbourhoods.Of(at[a], by_distance);
      first[a] = FitJet(points, chosen, at[a], towards, options.fitting_degree, patch, n);
      if (normals) (*normals)[a] = n;
      if (second)
        (*second)[a] = FitJet(*paired, chosen, at[a], towards, options.fitting_degree, patch, n);
    }
  };
  ParallelFor(at.size(), fit_range, {.max_threads = static_cast<size_t>(options.threads)});
}

}  // namespace

std::vector<SurfaceCurvature> JetCurvatureAt(const std::vector<Vec3>& points,
                                             const std::vector<uint32_t>& at,
                                             const JetOptions& options,
                                             std::vector<Vec3>* normals) {
  RequireJetInputs(points, at, options);
  std::vector<SurfaceCurvature> out;
  FitJetsAt(points, nullptr, at, options, out, nullptr, normals);
  return out;
}

PairedJets JetCurvatureAtPaired(const std::vector<Vec3>& points,
                                const std::vector<Vec3>& paired,
                                const std::vector<uint32_t>& at,
                                const JetOptions& options) {
  RequireJetInputs(points, at, options);
  if (paired.size() != points.size())
    throw InvalidInputError(Str("JetCurvatureAtPaired: ", paired.size(), " paired points for ",
                                points.size(), " points"));
  for (size_t i = 0; i < paired.size(); ++i)
    if (!paired[i].allFinite())
      throw InvalidInputError(Str("JetCurvatureAtPaired: paired point ", i, " is not finite"));
  PairedJets out;
  FitJetsAt(points, &paired, at, options, out.first, &out.second, nullptr);
  return out;
}

}  // namespace lensqc::metrology
