#include "metrology/synthetic_measurement.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::metrology {
namespace {

// At most this many points: a guard against a spec that would take hours (0.01 mm over 100 mm).
constexpr double kMaxPoints = 20e6;

std::vector<Vec2> PatternPositions(const MeasurementSpec& spec) {
  const double r_max = 0.5 * spec.aperture_diameter_mm;
  std::vector<Vec2> xy;
  if (spec.pattern == ScanPattern::kRaster) {
    const double h = spec.raster_step_mm;
    const int m = static_cast<int>(std::floor(r_max / h + 1e-9));
    for (int j = -m; j <= m; ++j) {
      const bool reverse = (j + m) % 2 == 1;  // meander, as a probing machine scans
      for (int ii = -m; ii <= m; ++ii) {
        const int i = reverse ? -ii : ii;
        const Vec2 p(i * h, j * h);
        if (p.norm() <= r_max + 1e-9) xy.push_back(p);
      }
    }
  } else {
    // r = a * theta with pitch 2 pi a = spacing; steps of equal arc length (ds^2 = r^2 dtheta^2
    // + a^2 dtheta^2).
    const double s = spec.spiral_spacing_mm;
    const double a = s / (2.0 * M_PI);
    xy.emplace_back(0.0, 0.0);
    double theta = 2.0 * M_PI * 0.5;  // first point half a turn out, r = s / 2
    while (a * theta <= r_max + 1e-9) {
      const double r = a * theta;
      xy.emplace_back(r * std::cos(theta), r * std::sin(theta));
      theta += s / std::sqrt(r * r + a * a);
    }
  }
  return xy;
}

// The surface point whose design (x, y) equals `xy`: Newton on S(u, v).xy - xy from `seed`.
bool SolveXy(const ExactSurface& design, const Vec2& xy, Vec2* uv, SurfacePoint* sp) {
  Vec2 q = *uv;
  for (int it = 0; it < 40; ++it) {
    *sp = design.Evaluate(q);
    const Vec2 r = sp->position.head<2>() - xy;
    if (r.norm() < 1e-12) {
      *uv = q;
      return true;
    }
    Eigen::Matrix2d J;
    J << sp->du.x(), sp->dv.x(), sp->du.y(), sp->dv.y();
    const double det = J.determinant();
    if (!(std::abs(det) > 1e-300)) return false;
    q -= J.inverse() * r;
    q = design.Domain().Clamp(q);
  }
  *sp = design.Evaluate(q);
  *uv = q;
  return (sp->position.head<2>() - xy).norm() < 1e-9;
}

}  // namespace

void MeasurementSpec::Validate() const {
  auto positive = [](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v))
      throw InvalidInputError(Str("MeasurementSpec.", name, " must be > 0, got ", v));
  };
  auto non_negative = [](double v, const char* name) {
    if (!(v >= 0) || !std::isfinite(v))
      throw InvalidInputError(Str("MeasurementSpec.", name, " must be >= 0, got ", v));
  };
  positive(aperture_diameter_mm, "aperture_diameter_mm");
  const double step = pattern == ScanPattern::kRaster ? raster_step_mm : spiral_spacing_mm;
  positive(step, pattern == ScanPattern::kRaster ? "raster_step_mm" : "spiral_spacing_mm");
  const double approx_points =
      M_PI * 0.25 * aperture_diameter_mm * aperture_diameter_mm / (step * step);
  if (approx_points > kMaxPoints)
    throw InvalidInputError(Str("MeasurementSpec: about ", approx_points,
                                " points requested (aperture / step); at most ", kMaxPoints));
  non_negative(probe_radius_mm, "probe_radius_mm");
  non_negative(noise_sigma_um, "noise_sigma_um");
  if (!std::isfinite(bump_amplitude_um))
    throw InvalidInputError("MeasurementSpec.bump_amplitude_um must be finite");
  if (bump_amplitude_um != 0) positive(bump_sigma_mm, "bump_sigma_mm");
  if (!bump_centre_mm.allFinite())
    throw InvalidInputError("MeasurementSpec.bump_centre_mm must be finite");
  if (!std::isfinite(astig_amplitude_um) || !std::isfinite(astig_axis_deg))
    throw InvalidInputError("MeasurementSpec.astig_amplitude_um and astig_axis_deg must be finite");
  if (outlier_count < 0)
    throw InvalidInputError(Str("MeasurementSpec.outlier_count must be >= 0, got ", outlier_count));
  if (outlier_count > 0) positive(outlier_magnitude_um, "outlier_magnitude_um");
  if (!measurement_from_design.translation.allFinite() ||
      std::abs(measurement_from_design.rotation.norm() - 1.0) > 1e-9)
    throw InvalidInputError(
        "MeasurementSpec.measurement_from_design must be a finite rigid transform");
}

SyntheticMeasurement GenerateMeasurement(const ExactSurface& design, const MeasurementSpec& spec) {
  spec.Validate();
  SyntheticMeasurement out;
  out.spec = spec;
  out.design_from_measurement = spec.measurement_from_design.Inverse();
  out.centres.source_path = "synthetic";
  const double r_max = 0.5 * spec.aperture_diameter_mm;
  const double axis_rad = spec.astig_axis_deg * M_PI / 180.0;
  const Aabb box = design.Bounds();
  const double z_above = box.Empty() ? 100.0 : box.max.z() + 1.0;

  std::vector<Vec2> xy = PatternPositions(spec);
  Vec2 uv = design.Domain().Center();
  bool have_seed = false;
  Vec2 last_xy = Vec2::Zero();
  for (const Vec2& p : xy) {
    // Scan order: the previous point is a good seed; after a jump, project from above.
    if (!have_seed ||
        (p - last_xy).norm() > 3.0 * std::max(spec.raster_step_mm, spec.spiral_spacing_mm))
      uv = design.Project(Vec3(p.x(), p.y(), z_above)).uv;
    SurfacePoint sp;
    Vec2 q = uv;
    if (!SolveXy(design, p, &q, &sp) || !design.Contains(q)) {
      ++out.skipped_outside_design;
      have_seed = false;
      continue;
    }
    uv = q;
    have_seed = true;
    last_xy = p;
    const double r = p.norm(), theta = std::atan2(p.y(), p.x());
    double defect = 0;
    if (spec.bump_amplitude_um != 0)
      defect += spec.bump_amplitude_um * std::exp(-(p - spec.bump_centre_mm).squaredNorm() /
                                                  (2.0 * spec.bump_sigma_mm * spec.bump_sigma_mm));
    if (spec.astig_amplitude_um != 0)
      defect +=
          spec.astig_amplitude_um * r * r / (r_max * r_max) * std::cos(2.0 * (theta - axis_rad));
    out.design_uv.push_back(q);
    out.design_points.push_back(sp.position);
    out.design_normals.push_back(sp.normal.normalized());
    out.defect_um.push_back(defect);
  }
  const size_t n = out.design_points.size();
  if (n == 0)
    throw InvalidInputError(Str("GenerateMeasurement: no pattern position lies on the design (",
                                design.Describe(), ")"));

  // Random draws after the geometry, in point order: reproducible for a seed whatever the design.
  std::mt19937_64 rng(spec.seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  out.noise_um.resize(n);
  for (size_t i = 0; i < n; ++i)
    out.noise_um[i] = spec.noise_sigma_um > 0 ? spec.noise_sigma_um * gauss(rng) : 0.0;
  out.is_outlier.assign(n, 0);
  std::vector<double> outlier_um(n, 0.0);
  const size_t outliers = std::min<size_t>(static_cast<size_t>(spec.outlier_count), n);
  if (outliers > 0) {
    std::vector<size_t> order(n);
    std::iota(order.begin(), order.end(), 0);
    // Partial Fisher-Yates: the first `outliers` entries are a uniform random subset.
    for (size_t i = 0; i < outliers; ++i) {
      std::uniform_int_distribution<size_t> pick(i, n - 1);
      std::swap(order[i], order[pick(rng)]);
      const double sign = std::uniform_int_distribution<int>(0, 1)(rng) ? 1.0 : -1.0;
      out.is_outlier[order[i]] = 1;
      outlier_um[order[i]] = sign * spec.outlier_magnitude_um;
    }
  }
  out.true_deviation_um.resize(n);
  out.centres.points.resize(n);
  out.centres.source_lines.resize(n);
  for (size_t i = 0; i < n; ++i) {
    out.true_deviation_um[i] = out.defect_um[i] + out.noise_um[i] + outlier_um[i];
    const Vec3 centre_in_design =
        out.design_points[i] +
        (out.true_deviation_um[i] * 1e-3 + spec.probe_radius_mm) * out.design_normals[i];
    out.centres.points[i] = spec.measurement_from_design * centre_in_design;
    out.centres.source_lines[i] = static_cast<long>(i) + 1;
  }
  LogDebug("synthetic measurement: ", n, " points, ", out.skipped_outside_design,
           " pattern positions off the design");
  return out;
}

}  // namespace lensqc::metrology
