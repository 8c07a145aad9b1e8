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

double Rms(const Eigen::VectorXd& v) {
  return v.size() ? std::sqrt(v.squaredNorm() / static_cast<double>(v.size())) : 0.0;
}

double Pv(const Eigen::VectorXd& v) { return v.size() ? v.maxCoeff() - v.minCoeff() : 0.0; }

// Least-squares coefficients of b by the columns of a; throws if they are not determined by the
// points. Beyond 131 072 rows through the Gram matrix of [a | b] (SolveTallLeastSquares: its
// columns are a few polynomials scaled to the unit disc, so it is well conditioned); at tactile
// sizes, and where that factor is singular or ill-conditioned (an exact fit, whose Gram is only
// semidefinite), a pivoted QR here: the QR's column-by-column Householder steps were most of
// this stage's 0.4 s at a million points.
Eigen::VectorXd SolveMatrix(const Eigen::MatrixXd& a, const Eigen::VectorXd& b, const char* what) {
  const Eigen::Index cols = a.cols();
  const std::optional<Eigen::VectorXd> gram = SolveTallLeastSquares(
      static_cast<size_t>(a.rows()), cols,
      [&](size_t r, double* row) {
        const auto i = static_cast<Eigen::Index>(r);
        Eigen::Map<Eigen::RowVectorXd>(row, cols) = a.row(i);
        return b(i);
      },
      TallFallback::kNone);
  if (gram) return *gram;
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(a);
  if (qr.rank() < cols)
    throw InvalidInputError(Str("ISO 10110-5 figures: the ", a.rows(),
                                " points do not determine the ", what,
                                " (too few or not spread over the aperture)"));
  return qr.solve(b);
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

namespace {

// The figures from the fits' whole matrices (pivoted QR, or the Gram beyond 131 072 rows):
// tactile point counts, and a scanner's exact fits.
Iso10110Figures FiguresOfMatrices(const std::vector<Vec2>& xy_mm, const std::vector<double>& values_um,
                                  const std::vector<size_t>& inside,
                                  const std::vector<ZernikeRadialSum>& radial_terms_of,
                                  Iso10110Figures f) {
  const Eigen::Index n = static_cast<Eigen::Index>(inside.size());
  const int radial_terms = static_cast<int>(radial_terms_of.size());
  // Columns 1, x/R, y/R, rho^2 (scaled so that the fits are well conditioned).
  Eigen::MatrixXd sphere(n, 4);
  Eigen::MatrixXd radial(n, radial_terms);
  Eigen::VectorXd d(n);
  ParallelFor(inside.size(), [&](size_t begin, size_t end) {
    for (Eigen::Index r = static_cast<Eigen::Index>(begin); r < static_cast<Eigen::Index>(end); ++r) {
      const Vec2 p = xy_mm[inside[static_cast<size_t>(r)]] / f.radius_mm;
      const double rho = p.norm();
      sphere.row(r) << 1.0, p.x(), p.y(), rho * rho;
      for (int k = 0; k < radial_terms; ++k) radial(r, k) = radial_terms_of[static_cast<size_t>(k)](rho);
      d(r) = values_um[inside[static_cast<size_t>(r)]];
    }
  });
  const Eigen::MatrixXd tilt = sphere.leftCols(3);
  const Eigen::VectorXd t = d - tilt * SolveMatrix(tilt, d, "piston and tilt");
  const Eigen::VectorXd s_coef = SolveMatrix(sphere, d, "best-fit sphere");
  const Eigen::VectorXd e = d - sphere * s_coef;
  const Eigen::VectorXd sym = radial * SolveMatrix(radial, e, "rotationally symmetric part");
  f.sagitta_error_um = s_coef(3);
  f.irregularity_pv_um = Pv(e);
  f.rotational_irregularity_pv_um = Pv(sym);
  f.rms_total_um = Rms(t);
  f.rms_irregularity_um = Rms(e);
  f.rms_asymmetric_um = Rms(e - sym);
  return f;
}

}  // namespace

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
  // A scanner's points (beyond 131 072) row by row through the Gram matrices, none held
  // (SolveTallLeastSquares); where a Gram is singular or ill-conditioned (an exact fit), and at
  // tactile sizes, which it leaves to the caller, the matrices below.
  const auto gram = [&](int cols, const TallRow& row) {
    return SolveTallLeastSquares(rows, cols, row, TallFallback::kNone);
  };
  const std::optional<Eigen::VectorXd> tilt_fit = gram(
      3,
      [&](size_t r, double* a) {
        const Vec2 p = point(r);
        a[0] = 1.0, a[1] = p.x(), a[2] = p.y();
        return value(r);
      });
  const std::optional<Eigen::VectorXd> sphere_fit = tilt_fit ? gram(4, sphere_row) : std::nullopt;
  std::optional<Eigen::VectorXd> radial_fit;
  if (sphere_fit) {
    const Eigen::VectorXd& s_coef = *sphere_fit;
    radial_fit = gram(radial_terms, [&](size_t r, double* a) {
      radial_row(r, a);
      double s[4];
      const double d = sphere_row(r, s);
      return d - (s[0] * s_coef(0) + s[1] * s_coef(1) + s[2] * s_coef(2) + s[3] * s_coef(3));
    });
  }
  if (!radial_fit) return FiguresOfMatrices(xy_mm, values_um, inside, radial_terms_of, f);
  const Eigen::VectorXd &tilt = *tilt_fit, &s_coef = *sphere_fit, &r_coef = *radial_fit;
  const auto irregular = [&](size_t r) {  // e: the value less the best-fit sphere
    double a[4];
    const double d = sphere_row(r, a);
    return d - (a[0] * s_coef(0) + a[1] * s_coef(1) + a[2] * s_coef(2) + a[3] * s_coef(3));
  };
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
