#include "core/power.h"

#include <cmath>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc {

void ValidateRefractiveIndex(double n) {
  if (!(n > 1.0 && n < 3.0))
    throw InvalidInputError(Str("refractive index must be in (1, 3), got ", n));
}

double TaboAxisDeg(const Vec3& direction) {
  double deg = std::atan2(direction.y(), direction.x()) * 180.0 / M_PI;
  deg = std::fmod(deg + 360.0, 180.0);
  if (deg >= 180.0 - 1e-12) deg = 0.0;
  return deg;
}

SurfacePower PowerFromCurvature(const SurfaceCurvature& c, double refractive_index) {
  const double scale = (refractive_index - 1.0) * 1000.0;  // 1/mm -> dioptres
  SurfacePower p;
  p.mean_sphere_dpt = scale * 0.5 * (c.k1 + c.k2);
  p.cylinder_dpt = scale * std::abs(c.k1 - c.k2);
  p.axis_deg = p.cylinder_dpt > 1e-9 ? TaboAxisDeg(c.k1 >= c.k2 ? c.dir2 : c.dir1) : 0.0;
  p.gaussian_per_m2 = c.k1 * c.k2 * 1e6;
  return p;
}

PowerVector ToPowerVector(const SurfacePower& p) {
  const double two_a = 2.0 * p.axis_deg * M_PI / 180.0;
  const double half_c = 0.5 * p.cylinder_dpt;
  return PowerVector{p.mean_sphere_dpt, -half_c * std::cos(two_a), -half_c * std::sin(two_a)};
}

SurfacePower FromPowerVector(const PowerVector& v) {
  SurfacePower p;
  p.mean_sphere_dpt = v.m_dpt;
  p.cylinder_dpt = 2.0 * std::hypot(v.j0_dpt, v.j45_dpt);
  if (p.cylinder_dpt > 1e-9) {
    double deg = 0.5 * std::atan2(-v.j45_dpt, -v.j0_dpt) * 180.0 / M_PI;  // (-90, 90]
    if (deg < 0) deg += 180.0;
    if (deg >= 180.0 - 1e-12) deg = 0.0;
    p.axis_deg = deg;
  }
  return p;
}

double SphereOf(const PowerVector& v) { return v.m_dpt - std::hypot(v.j0_dpt, v.j45_dpt); }

PowerVector operator-(const PowerVector& a, const PowerVector& b) {
  return PowerVector{a.m_dpt - b.m_dpt, a.j0_dpt - b.j0_dpt, a.j45_dpt - b.j45_dpt};
}
PowerVector operator+(const PowerVector& a, const PowerVector& b) {
  return PowerVector{a.m_dpt + b.m_dpt, a.j0_dpt + b.j0_dpt, a.j45_dpt + b.j45_dpt};
}

PowerError VectorDifference(const PowerVector& measured, const PowerVector& design) {
  PowerError e;
  e.delta = measured - design;
  const SurfacePower d = FromPowerVector(e.delta);
  e.mean_sphere_error_dpt = e.delta.m_dpt;
  e.cylinder_error_dpt = d.cylinder_dpt;
  e.cylinder_error_axis_deg = d.axis_deg;
  return e;
}

double AxisDifferenceDeg(double to_deg, double from_deg) {
  double d = std::fmod(to_deg - from_deg, 180.0);  // (-180, 180)
  if (d <= -90.0) d += 180.0;
  if (d > 90.0) d -= 180.0;
  return d;
}

}  // namespace lensqc
