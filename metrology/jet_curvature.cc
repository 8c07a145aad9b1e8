// The one translation unit with CGAL's jet fitting.
#include "metrology/jet_curvature.h"

#include <CGAL/Monge_via_jet_fitting.h>
#include <CGAL/Simple_cartesian.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"

namespace lensqc::metrology {
namespace {

using Kernel = CGAL::Simple_cartesian<double>;
using Fitting = CGAL::Monge_via_jet_fitting<Kernel>;

Vec3 ToVec(const Kernel::Vector_3& v) { return Vec3(v.x(), v.y(), v.z()); }


constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Whether the patch spans no plane: all points coincide or lie on one line (repeated points, a
// scan line). A jet fit there has no answer; the point's curvature is reported as not fitted.
bool Degenerate(const std::vector<Kernel::Point_3>& patch) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : patch) mean += Eigen::Vector3d(p.x(), p.y(), p.z());
  mean /= static_cast<double>(patch.size());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (const auto& p : patch) {
    const Eigen::Vector3d d = Eigen::Vector3d(p.x(), p.y(), p.z()) - mean;
    cov += d * d.transpose();
  }
  const Eigen::Vector3d ev = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(
                                 cov, Eigen::EigenvaluesOnly).eigenvalues();  // ascending
  return !(ev(2) > 0) || !(ev(1) > 1e-12 * ev(2));
}

// All NaN: no fit at this point (callers test std::isfinite(mean)).
SurfaceCurvature NotFitted() {
  SurfaceCurvature c;
  c.k1 = c.k2 = c.mean = c.gaussian = kNaN;
  c.dir1 = c.dir2 = Vec3::Constant(kNaN);
  return c;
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

std::vector<SurfaceCurvature> JetCurvatureAt(const std::vector<Vec3>& points,
                                             const std::vector<uint32_t>& at,
                                             const JetOptions& options,
                                             std::vector<Vec3>* normals) {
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
  const NeighborIndex index(points);
  const Vec3 towards = options.towards.normalized();
  std::vector<SurfaceCurvature> out(at.size());
  if (normals) normals->assign(at.size(), Vec3::UnitZ());

  auto fit_range = [&](size_t begin, size_t end) {
    Fitting fitting;
    std::vector<Kernel::Point_3> patch;
    patch.reserve(static_cast<size_t>(options.k));
    std::vector<std::pair<double, uint32_t>> by_distance;
    const size_t cap = static_cast<size_t>(std::max(options.k, options.max_points));
    for (size_t a = begin; a < end; ++a) {
      const size_t i = at[a];
      // Nearest first: CGAL fits around the first point of the range. With a radius, the patch
      // is every point within it (nearest first, at least k, at most max_points).
      patch.clear();
      std::vector<uint32_t> chosen;
      if (options.radius_mm > 0) chosen = index.WithinRadius(points[i], options.radius_mm);
      if (chosen.size() < static_cast<size_t>(options.k)) {
        chosen = index.Nearest(points[i], options.k);  // sparse: the k nearest
      } else {
        // Every point within the radius, nearest first; more than max_points: an even subsample
        // in distance order, so the fit still spans the whole radius (its physical size, and so
        // its smoothing, must not shrink as the density grows).
        by_distance.clear();
        for (uint32_t j : chosen) by_distance.emplace_back((points[j] - points[i]).squaredNorm(), j);
        std::sort(by_distance.begin(), by_distance.end());
        const size_t m = by_distance.size(), keep = std::min(m, cap);
        chosen.clear();
        for (size_t q = 0; q < keep; ++q) chosen.push_back(by_distance[q * m / keep].second);
      }
      for (uint32_t j : chosen) patch.emplace_back(points[j].x(), points[j].y(), points[j].z());
      patch.front() = Kernel::Point_3(points[i].x(), points[i].y(), points[i].z());
      if (Degenerate(patch)) {  // CGAL's fit divides by the patch's size: NaN, then a crash
        out[a] = NotFitted();
        if (normals) (*normals)[a] = Vec3::Constant(kNaN);
        continue;
      }
      const Fitting::Monge_form monge =
          fitting(patch.begin(), patch.end(), options.fitting_degree, options.monge_degree);
      // Monge form: z = (k1 x^2 + k2 y^2)/2 + ... over (d1, d2, n), n of arbitrary sign. With n
      // turned towards the measured side (s = +-1), heights along it are s z; lensqc counts convex
      // (centre of curvature on the -normal side, z' = -x^2/2R) as positive: kappa = -s k.
      Vec3 n = ToVec(monge.normal_direction());
      const double s = n.dot(towards) >= 0 ? 1.0 : -1.0;
      n *= s;
      const double c1 = -s * monge.principal_curvatures(0);
      const double c2 = -s * monge.principal_curvatures(1);
      const Vec3 d1 = ToVec(monge.maximal_principal_direction()).normalized();
      const Vec3 d2 = ToVec(monge.minimal_principal_direction()).normalized();
      SurfaceCurvature& c = out[a];
      if (c1 >= c2) {
        c.k1 = c1, c.k2 = c2, c.dir1 = d1, c.dir2 = d2;
      } else {
        c.k1 = c2, c.k2 = c1, c.dir1 = d2, c.dir2 = d1;
      }
      c.mean = 0.5 * (c.k1 + c.k2);
      c.gaussian = c.k1 * c.k2;
      c.umbilic = std::abs(c.k1 - c.k2) <= 1e-12;
      if (normals) (*normals)[a] = n.normalized();
    }
  };

  ParallelFor(at.size(), fit_range, {.max_threads = static_cast<size_t>(options.threads)});
  return out;
}

}  // namespace lensqc::metrology
