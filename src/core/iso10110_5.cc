#include "core/iso10110_5.h"

#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>

#include "core/errors.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/zernike.h"

namespace lensqc {
namespace {

// A residual's range and RMS, gathered point by point.
struct Spread {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo, sum2 = 0;
  size_t n = 0;
  void Add(double v) { lo = std::min(lo, v), hi = std::max(hi, v), sum2 += v * v, ++n; }
  double Pv() const { return n ? hi - lo : 0.0; }
  double Rms() const { return n ? std::sqrt(sum2 / static_cast<double>(n)) : 0.0; }
};

// The least-squares coefficients of a fit given row by row (SolveTallLeastSquares: a scanner's
// million points go through the Gram matrix, never a matrix of all rows); throws if they are not
// determined by the points.
Eigen::VectorXd Solve(size_t rows, int cols, const TallRow& row, const char* what) {
  std::optional<Eigen::VectorXd> x = SolveTallLeastSquares(rows, cols, row);
  if (!x)
    throw InvalidInputError(Str("ISO 10110-5 figures: the ", rows, " points do not determine the ",
                                what, " (too few or not spread over the aperture)"));
  return *x;
}

// Rounds up to 0.001 (1 nm in µm), with a margin for the binary representation of the value.
std::string Up3(double v) {
  const double up = std::ceil(v * 1000.0 - 1e-6) / 1000.0;
  char text[64];
  std::snprintf(text, sizeof text, "%.3f", std::max(0.0, up));
  return text;
}

}  // namespace

void Iso10110Options::Validate() const {
  if (!(radius_mm >= 0.0) || !std::isfinite(radius_mm))
    throw InvalidInputError(
        Str("ISO 10110-5 aperture radius must be 0 (automatic) or more, got ", radius_mm, " mm"));
  if (radial_order < 2 || radial_order > 20 || radial_order % 2 != 0)
    throw InvalidInputError(
        Str("ISO 10110-5 radial order must be even, 2 to 20, got ", radial_order));
}

std::string Iso10110Figures::Notation() const {
  return "3/" + Up3(std::abs(sagitta_error_um)) + "(" + Up3(irregularity_pv_um) + "/" +
         Up3(rotational_irregularity_pv_um) + ") RMSt<" + Up3(rms_total_um) + "; RMSi<" +
         Up3(rms_irregularity_um) + "; RMSa<" + Up3(rms_asymmetric_um);
}

Iso10110Figures ComputeIso10110Figures(const std::vector<Vec2>& xy_mm,
                                       const std::vector<double>& values_um,
                                       const Iso10110Options& options) {
  options.Validate();
  if (xy_mm.size() != values_um.size())
    throw InvalidInputError(
        Str("ISO 10110-5 figures: ", xy_mm.size(), " points but ", values_um.size(), " values"));
  Iso10110Figures f;
  f.radius_mm = options.radius_mm;
  if (f.radius_mm == 0.0)
    for (const Vec2& p : xy_mm) f.radius_mm = std::max(f.radius_mm, p.norm());
  std::vector<size_t> inside;
  for (size_t i = 0; i < xy_mm.size(); ++i) {
    if (!std::isfinite(values_um[i]) || !xy_mm[i].allFinite())
      throw InvalidInputError(Str("ISO 10110-5 figures: point ", i, " is not finite"));
    if (xy_mm[i].norm() <= f.radius_mm * (1 + 1e-9)) inside.push_back(i);
  }
  const Eigen::Index n = static_cast<Eigen::Index>(inside.size());
  const int radial_terms = options.radial_order / 2 + 1;
  f.count = inside.size();
  if (!(f.radius_mm > 0) || n < radial_terms + 3)
    throw InvalidInputError(
        Str("ISO 10110-5 figures: ", n, " points within ", f.radius_mm, " mm, too few"));
  // ZernikeRadial(2k, 0, .)'s sums, their coefficients worked out once.
  std::vector<ZernikeRadialSum> radial_terms_of;
  for (int k = 0; k < radial_terms; ++k) radial_terms_of.emplace_back(2 * k, 0);
  // Columns 1, x/R, y/R, rho^2 (scaled so that the fits are well conditioned), made for each row
  // as a fit asks for it.
  const auto point = [&](size_t r) { return Vec2(xy_mm[inside[r]] / f.radius_mm); };
  const auto value = [&](size_t r) { return values_um[inside[r]]; };
  const auto sphere_row = [&](size_t r, double* a) {
    const Vec2 p = point(r);
    a[0] = 1.0, a[1] = p.x(), a[2] = p.y(), a[3] = p.squaredNorm();
    return value(r);
  };
  const auto radial_row = [&](size_t r, double* a) {
    const double rho = point(r).norm();
    for (int k = 0; k < radial_terms; ++k) a[k] = radial_terms_of[static_cast<size_t>(k)](rho);
  };
  const size_t rows = inside.size();
  const Eigen::VectorXd tilt = Solve(
      rows, 3,
      [&](size_t r, double* a) {
        const Vec2 p = point(r);
        a[0] = 1.0, a[1] = p.x(), a[2] = p.y();
        return value(r);
      },
      "piston and tilt");
  const Eigen::VectorXd s_coef = Solve(rows, 4, sphere_row, "best-fit sphere");
  const auto irregular = [&](size_t r) {  // e: the value less the best-fit sphere
    double a[4];
    const double d = sphere_row(r, a);
    return d - (a[0] * s_coef(0) + a[1] * s_coef(1) + a[2] * s_coef(2) + a[3] * s_coef(3));
  };
  const Eigen::VectorXd r_coef = Solve(
      rows, radial_terms,
      [&](size_t r, double* a) {
        radial_row(r, a);
        return irregular(r);
      },
      "rotationally symmetric part");
  Spread t, e, sym, asym;
  std::vector<double> a(static_cast<size_t>(std::max(4, radial_terms)));
  for (size_t r = 0; r < rows; ++r) {
    const double d = sphere_row(r, a.data());
    t.Add(d - (a[0] * tilt(0) + a[1] * tilt(1) + a[2] * tilt(2)));
    const double er = irregular(r);
    radial_row(r, a.data());
    double sr = 0;
    for (int k = 0; k < radial_terms; ++k) sr += a[static_cast<size_t>(k)] * r_coef(k);
    e.Add(er), sym.Add(sr), asym.Add(er - sr);
  }
  f.sagitta_error_um = s_coef(3);
  f.irregularity_pv_um = e.Pv();
  f.rotational_irregularity_pv_um = sym.Pv();
  f.rms_total_um = t.Rms();
  f.rms_irregularity_um = e.Rms();
  f.rms_asymmetric_um = asym.Rms();
  return f;
}

}  // namespace lensqc
