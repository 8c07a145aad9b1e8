#include "qc/lens/design_symmetry.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace lensqc::qc {
namespace {

// Points of the face above a polar pattern of (x, y) within options.radius_mm (the foot points
// of (x, y, z of the apex)); samples whose foot point is not inside the face are left out.
std::vector<Vec3> FaceSamples(const ExactSurface& design, const SymmetryTestOptions& o) {
  const FootPoint apex = design.Project(Vec3::Zero());
  const double z0 = apex.position.z();
  std::vector<Vec3> samples;
  auto add = [&](double x, double y) {
    const FootPoint f = design.Project(Vec3(x, y, z0));
    if (f.converged && f.inside) samples.push_back(f.position);
  };
  add(0, 0);
  const int rings = std::max(1, o.rings);
  for (int r = 1; r <= rings; ++r) {
    const double radius = o.radius_mm * r / rings;
    const int n = std::max(6, o.per_ring * r / rings);
    for (int k = 0; k < n; ++k) {
      // Offset each ring by half a step so that no two rings line up along one meridian.
      const double a = 2 * M_PI * (k + 0.5 * (r % 2)) / n;
      add(radius * std::cos(a), radius * std::sin(a));
    }
  }
  return samples;
}

// SymmetryDefectUm over samples already taken.
double DefectOver(const ExactSurface& design, const std::vector<Vec3>& samples,
                  const Rigid3d& motion) {
  if (samples.empty()) return std::numeric_limits<double>::quiet_NaN();
  double worst = 0;
  size_t compared = 0;
  for (const Vec3& p : samples) {
    const FootPoint f = design.Project(motion * p);
    if (!f.converged || !f.inside) continue;
    worst = std::max(worst, std::abs(f.signed_distance_mm));
    ++compared;
  }
  if (2 * compared < samples.size()) return std::numeric_limits<double>::quiet_NaN();
  return worst * 1e3;
}

}  // namespace

double SymmetryDefectUm(const ExactSurface& design, const Rigid3d& motion,
                        const SymmetryTestOptions& options) {
  return DefectOver(design, FaceSamples(design, options), motion);
}

bool HasHalfTurnSymmetry(const ExactSurface& design, const SymmetryTestOptions& options) {
  const Rigid3d half_turn = Rigid3d::FromAxisAngle(Vec3::UnitZ(), M_PI, Vec3::Zero());
  return SymmetryDefectUm(design, half_turn, options) <= options.tolerance_um;
}

bool IsSymmetryDirection(const ExactSurface& design, const Vec3& omega, const Vec3& t,
                         const SymmetryTestOptions& options) {
  const std::vector<Vec3> samples = FaceSamples(design, options);
  double largest = 0;
  for (const Vec3& p : samples) largest = std::max(largest, (omega.cross(p) + t).norm());
  if (!(largest > 0) || !std::isfinite(largest)) return false;
  const double s = 2.0 / largest;  // no sample moves by more than 2 mm
  // The motion exp(s (omega, t)) exactly (a screw): a first-order step would leave a rotation
  // about a far centre (a sphere's) off the face by its second-order term.
  const Vec3 w = s * omega, v = s * t;
  const double theta = w.norm();
  Mat3 wx;
  wx << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  Mat3 V = Mat3::Identity();
  if (theta > 1e-12)
    V += (1 - std::cos(theta)) / (theta * theta) * wx +
         (theta - std::sin(theta)) / (theta * theta * theta) * wx * wx;
  const Rigid3d motion = theta > 0 ? Rigid3d::FromAxisAngle(w, theta, V * v)
                                   : Rigid3d(Eigen::Quaterniond::Identity(), v);
  return DefectOver(design, samples, motion) <= options.tolerance_um;
}

}  // namespace lensqc::qc
