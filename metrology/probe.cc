#include "metrology/probe.h"

#include <Eigen/Eigenvalues>
#include <cmath>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"

namespace lensqc::metrology {

std::vector<Vec3> EstimateNormals(const std::vector<Vec3>& points, int k, const Vec3& towards) {
  if (k < 3) throw InvalidInputError(Str("EstimateNormals: k must be >= 3, got ", k));
  if (static_cast<size_t>(k) > points.size())
    throw InvalidInputError(
        Str("EstimateNormals: k = ", k, " exceeds the ", points.size(), " points"));
  if (!towards.allFinite() || towards.norm() == 0)
    throw InvalidInputError("EstimateNormals: 'towards' must be a finite non-zero direction");
  const NeighborIndex index(points);
  std::vector<Vec3> normals(points.size());
  ParallelFor(points.size(), [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const std::vector<uint32_t> nb = index.Nearest(points[i], k);
      Vec3 mean = Vec3::Zero();
      for (uint32_t j : nb) mean += points[j];
      mean /= static_cast<double>(nb.size());
      Mat3 cov = Mat3::Zero();
      for (uint32_t j : nb) {
        const Vec3 d = points[j] - mean;
        cov += d * d.transpose();
      }
      const Eigen::SelfAdjointEigenSolver<Mat3> eig(cov);
      // Eigenvalues ascending: the normal is the first vector; the middle one must be clearly
      // non-zero or the neighbourhood is a line and has no plane.
      if (!(eig.eigenvalues()[1] > 1e-12 * eig.eigenvalues()[2]))
        throw InvalidInputError(
            Str("EstimateNormals: the ", k, " neighbours of point ", i, " lie on a line"));
      Vec3 n = eig.eigenvectors().col(0).normalized();
      if (n.dot(towards) < 0) n = -n;
      normals[i] = n;
    }
  });
  return normals;
}

PointSet CompensateProbe(const PointSet& centres,
                         double probe_radius_mm,
                         const std::vector<Vec3>& normals) {
  if (!(probe_radius_mm >= 0) || !std::isfinite(probe_radius_mm))
    throw InvalidInputError(
        Str("CompensateProbe: probe radius must be >= 0 mm, got ", probe_radius_mm));
  if (normals.size() != centres.size())
    throw InvalidInputError(
        Str("CompensateProbe: ", normals.size(), " normals for ", centres.size(), " points"));
  PointSet out;
  out.source_path = centres.source_path;
  out.source_lines = centres.source_lines;
  out.points.resize(centres.size());
  out.normals.resize(centres.size());
  for (size_t i = 0; i < centres.size(); ++i) {
    const double len = normals[i].norm();
    if (!normals[i].allFinite() || !(len > 0))
      throw InvalidInputError(Str("CompensateProbe: normal ", i, " is zero or not finite"));
    const Vec3 n = normals[i] / len;
    out.normals[i] = n;
    out.points[i] = centres.points[i] - probe_radius_mm * n;
  }
  return out;
}

PointSet CompensateProbeWithJetNormals(const PointSet& centres,
                                       double probe_radius_mm,
                                       const JetOptions& jet) {
  if (!(probe_radius_mm >= 0) || !std::isfinite(probe_radius_mm))
    throw InvalidInputError(
        Str("CompensateProbe: probe radius must be >= 0 mm, got ", probe_radius_mm));
  if (probe_radius_mm == 0) return centres;
  std::vector<Vec3> normals;
  JetCurvature(centres.points, jet, &normals);
  return CompensateProbe(centres, probe_radius_mm, normals);
}

}  // namespace lensqc::metrology
