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

}  // namespace lensqc
