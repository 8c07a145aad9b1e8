#include "qc/check/correction.h"

#include <Eigen/LU>
#include <cmath>
#include <limits>
#include <memory>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"

namespace lensqc::qc {

void CorrectionOptions::Validate() const {
  if (!(grid_step_mm >= 0.05 && grid_step_mm <= 5.0))
    throw InvalidInputError(
        Str("option --correction-step: expected 0.05 to 5 mm, got ", grid_step_mm));
  if (!(blank_diameter_mm >= 0.0) || !std::isfinite(blank_diameter_mm))
    throw InvalidInputError(
        Str("option --blank-mm: expected 0 (from the design) or more, got ", blank_diameter_mm));
  if (eye != "R" && eye != "L")
    throw InvalidInputError("option --eye: expected R or L, got '" + Excerpt(eye) + "'");
  if (surface.empty() || surface.find_first_of(";= \t\r\n") != std::string::npos)
    throw InvalidInputError("correction surface letter must be one token such as F or B");
}

bool DesignZAt(
    const ExactSurface& design, double x_mm, double y_mm, double* z_mm, Vec3* normal, Vec2* seed) {
  const UvBox box = design.Domain();
  Vec2 uv;
  if (seed && box.Contains(*seed)) {
    uv = *seed;
  } else {
    const Aabb b = design.Bounds();
    uv = design.Project(Vec3(x_mm, y_mm, b.max.z())).uv;
  }
  const Vec2 target(x_mm, y_mm);
  for (int it = 0; it < 30; ++it) {
    const SurfacePoint sp = design.Evaluate(uv);
    const Vec2 r = sp.position.head<2>() - target;
    if (r.norm() < 1e-11) {
      if (!design.Contains(uv)) return false;
      *z_mm = sp.position.z();
      if (normal) *normal = sp.normal;
      if (seed) *seed = uv;
      return true;
    }
    Eigen::Matrix2d j;
    j.col(0) = sp.du.head<2>();
    j.col(1) = sp.dv.head<2>();
    if (std::abs(j.determinant()) < 1e-14) return false;
    const Vec2 step = j.partialPivLu().solve(r);
    uv = box.Clamp(uv - step);
    if (it > 0 && step.norm() < 1e-15) break;
  }
  return false;
}

CorrectionGrid MakeCorrectionGrid(const ExactSurface& design,
                                  const ZernikeFit& deviation_um,
                                  const CorrectionOptions& options,
                                  const MeasuredArea* measured) {
  options.Validate();
  if (deviation_um.coefficients.empty() || !(deviation_um.radius_mm > 0))
    throw InvalidInputError("correction surface: the deviation's Zernike fit is empty");
  std::vector<Vec3> measured_points;  // z = 0: distances in the design's xy
  if (measured) {
    if (measured->points_mm.empty() || !(measured->radius_mm > 0) ||
        !std::isfinite(measured->radius_mm))
      throw InvalidInputError(
          Str("correction surface: the measured area needs points and a radius > 0, got ",
              measured->points_mm.size(), " points and ", measured->radius_mm, " mm"));
    measured_points.reserve(measured->points_mm.size());
    for (const Vec2& p : measured->points_mm) measured_points.emplace_back(p.x(), p.y(), 0.0);
  }
  const std::unique_ptr<NeighborIndex> near =
      measured ? std::make_unique<NeighborIndex>(measured_points) : nullptr;
  auto is_measured = [&](double x, double y) {
    if (!near) return true;
    const Vec3 node(x, y, 0.0);
    return near->AnyWithin(node, measured->radius_mm);
  };
  double side = options.blank_diameter_mm;
  if (side == 0.0) {
    const Aabb b = design.Bounds();
    side = 2 * std::min({-b.min.x(), b.max.x(), -b.min.y(), b.max.y()});
    if (!(side > 0))
      throw InvalidInputError(
          "correction surface: the design does not cover its origin; give --blank-mm");
  }
  const int steps = static_cast<int>(std::floor(side / options.grid_step_mm + 1e-9));
  if (steps < 1)
    throw InvalidInputError(Str("option --blank-mm: ", side, " mm is less than one grid step"));
  CorrectionGrid out;
  SagGrid& g = out.grid;
  g.columns = g.rows = steps + 1;
  g.width_mm = g.height_mm = steps * options.grid_step_mm;
  g.eye = options.eye;
  g.surface = options.surface;
  g.z_mm.assign(static_cast<size_t>(g.columns) * g.rows, std::numeric_limits<double>::quiet_NaN());
  const double radius = deviation_um.radius_mm * (1 + 1e-9);
  for (int r = 0; r < g.rows; ++r) {
    Vec2 seed(std::numeric_limits<double>::infinity(), 0.0);  // a fresh seed for every row
    for (int c = 0; c < g.columns; ++c) {
      const double x = g.X(c), y = g.Y(r);
      if (std::hypot(x, y) > radius) {
        ++out.outside_radius_nodes;
        continue;
      }
      if (!is_measured(x, y)) {
        ++out.unmeasured_nodes;
        continue;
      }
      double z = 0;
      Vec3 n;
      if (!DesignZAt(design, x, y, &z, &n, &seed) || !(n.z() > 0.1)) {
        ++out.off_design_nodes;
        seed = Vec2(std::numeric_limits<double>::infinity(), 0.0);
        continue;
      }
      const double d_um = deviation_um.Evaluate(x, y);
      const double dz_mm = -d_um * 1e-3 / n.z();
      g.At(c, r) = z + dz_mm;
      out.max_abs_correction_um = std::max(out.max_abs_correction_um, std::abs(dz_mm) * 1e3);
      ++out.known_nodes;
    }
  }
  return out;
}

}  // namespace lensqc::qc
