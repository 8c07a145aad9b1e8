#include "core/zernike.h"

#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <optional>
#include <cstdlib>
#include <utility>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "core/parallel.h"

namespace lensqc {
namespace {

constexpr int kMaxOrder = 20;  // 231 terms; the factorials below stay exact in double

struct NamedTerm {
  int j;
  const char* name;
  const char* key;
};

// Common names as ANSI Z80.28 and the ophthalmic literature use them; "vertical" / "horizontal"
// refer to the y / x axis of the design frame.
constexpr NamedTerm kNamed[] = {
    {0, "piston", "piston"},
    {1, "tilt y (vertical)", "tilt_y"},
    {2, "tilt x (horizontal)", "tilt_x"},
    {3, "astigmatism 45° (oblique)", "astigmatism_oblique"},
    {4, "defocus", "defocus"},
    {5, "astigmatism 0°/90° (vertical)", "astigmatism_vertical"},
    {6, "trefoil (vertical)", "trefoil_vertical"},
    {7, "coma (vertical)", "coma_vertical"},
    {8, "coma (horizontal)", "coma_horizontal"},
    {9, "trefoil (oblique)", "trefoil_oblique"},
    {10, "quadrafoil (oblique)", "quadrafoil_oblique"},
    {11, "secondary astigmatism (oblique)", "secondary_astigmatism_oblique"},
    {12, "primary spherical", "spherical"},
    {13, "secondary astigmatism (vertical)", "secondary_astigmatism_vertical"},
    {14, "quadrafoil (vertical)", "quadrafoil_vertical"},
    {24, "secondary spherical", "secondary_spherical"},
    {40, "tertiary spherical", "tertiary_spherical"},
};

const NamedTerm* FindNamed(int j) {
  for (const NamedTerm& t : kNamed)
    if (t.j == j) return &t;
  return nullptr;
}

double Factorial(int k) {
  double f = 1.0;
  for (int i = 2; i <= k; ++i) f *= i;
  return f;
}

// The terms of R_n^|m|(rho)'s explicit sum, in order: term(signed coefficient, power of rho)
// (exact coefficients up to order 20).
template <class Term>
void ForEachRadialTerm(int n, int m, Term term) {
  m = std::abs(m);
  for (int s = 0; s <= (n - m) / 2; ++s) {
    const double c =
        Factorial(n - s) / (Factorial(s) * Factorial((n + m) / 2 - s) * Factorial((n - m) / 2 - s));
    term(s % 2 ? -c : c, n - 2 * s);
  }
}

double Radial(int n, int m, double rho) {
  double sum = 0.0;
  ForEachRadialTerm(n, m, [&](double c, int k) { sum += c * std::pow(rho, k); });
  return sum;
}

// The normalisation of Z_n^m over the unit disk (ANSI Z80.28).
double Norm(const ZernikeIndex& z) { return std::sqrt(2.0 * (z.n + 1) / (z.m == 0 ? 2.0 : 1.0)); }

// The design matrix's rows, term by term as ZernikeValue computes them (the same radial terms and
// norm, the same operations in the same order, so the same bits), with what a row shares worked
// out once: each term's signed coefficients and norm, and per point the powers of rho and the
// cosines and sines of m theta.
class ZernikeRows {
 public:
  explicit ZernikeRows(int order) : order_(order) {
    for (int j = 0; j < ZernikeTermCount(order); ++j) {
      const ZernikeIndex z = ZernikeNm(j);
      Term t;
      t.m = z.m;
      t.norm = Norm(z);
      ForEachRadialTerm(z.n, z.m, [&t](double c, int k) { t.sum.push_back({c, k}); });
      terms_.push_back(std::move(t));
    }
  }
  Eigen::Index Terms() const { return static_cast<Eigen::Index>(terms_.size()); }
  // Row `row` of `a` (a matrix or a block of one): the terms at the point (x, y) of the unit disc
  // (x = rho cos theta, y = rho sin theta). The powers of rho by products, cos and sin of k theta
  // by the angle-sum recurrence from cos and sin of theta (no pow, atan2, cos or sin: they were
  // most of a million-point fit's rows); the recurrence's rounding grows as k, 1e-15 at order 20.
  template <class Matrix>
  void Fill(const Vec2& unit_xy, Matrix& a, Eigen::Index row) const {
    double power[kMaxOrder + 1], cosine[kMaxOrder + 1], sine[kMaxOrder + 1];
    const double rho = unit_xy.norm();
    const double c1 = rho > 0 ? unit_xy.x() / rho : 1.0, s1 = rho > 0 ? unit_xy.y() / rho : 0.0;
    power[0] = 1.0, cosine[0] = 1.0, sine[0] = 0.0;
    for (int k = 1; k <= order_; ++k) {
      power[k] = power[k - 1] * rho;
      cosine[k] = cosine[k - 1] * c1 - sine[k - 1] * s1;
      sine[k] = sine[k - 1] * c1 + cosine[k - 1] * s1;
    }
    for (size_t j = 0; j < terms_.size(); ++j) {
      const Term& t = terms_[j];
      double radial = 0.0;
      for (const auto& [c, k] : t.sum) radial += c * power[k];
      a(row, static_cast<Eigen::Index>(j)) = t.m > 0   ? t.norm * radial * cosine[t.m]
                                             : t.m < 0 ? t.norm * radial * sine[-t.m]
                                                       : t.norm * radial;
    }
  }

 private:
  struct Term {
    int m = 0;
    double norm = 0.0;
    std::vector<std::pair<double, int>> sum;  // signed coefficient, power of rho
  };
  int order_;
  std::vector<Term> terms_;
};

}  // namespace

double ZernikeRadial(int n, int m, double rho) { return Radial(n, m, rho); }

ZernikeRadialSum::ZernikeRadialSum(int n, int m) {
  ForEachRadialTerm(n, m, [&](double c, int k) { terms_.emplace_back(c, k); });
  std::sort(terms_.begin(), terms_.end(),
            [](const auto& a, const auto& b) { return a.second < b.second; });
}

ZernikeIndex ZernikeNm(int j) {
  if (j < 0) throw InvalidInputError(Str("Zernike index j must be 0 or more, got ", j));
  int n = 0;
  while ((n + 1) * (n + 2) / 2 <= j) ++n;
  return {n, 2 * j - n * (n + 2)};
}

int ZernikeJ(int n, int m) {
  if (n < 0 || std::abs(m) > n || (n - m) % 2 != 0)
    throw InvalidInputError(Str("no Zernike term (n, m) = (", n, ", ", m, ")"));
  return (n * (n + 2) + m) / 2;
}

int ZernikeTermCount(int order) { return (order + 1) * (order + 2) / 2; }

double ZernikeValue(int j, double rho, double theta_rad) {
  const ZernikeIndex z = ZernikeNm(j);
  const double norm = Norm(z);
  const double radial = Radial(z.n, z.m, rho);
  if (z.m > 0) return norm * radial * std::cos(z.m * theta_rad);
  if (z.m < 0) return norm * radial * std::sin(-z.m * theta_rad);
  return norm * radial;
}

std::string ZernikeName(int j) {
  if (const NamedTerm* t = FindNamed(j)) return t->name;
  const ZernikeIndex z = ZernikeNm(j);
  return Str("Z(", z.n, ",", z.m, ")");
}

std::string ZernikeKey(int j) {
  if (const NamedTerm* t = FindNamed(j)) return t->key;
  const ZernikeIndex z = ZernikeNm(j);
  return Str("z_", z.n, z.m < 0 ? "_minus_" : "_", std::abs(z.m));
}

bool ZernikeIsNamed(int j) { return FindNamed(j) != nullptr; }

void ZernikeFitOptions::Validate() const {
  if (order < 0 || order > kMaxOrder)
    throw InvalidInputError(
        Str("option --zernike-order: expected 0 to ", kMaxOrder, ", got ", order));
  if (!(radius_mm >= 0.0) || !std::isfinite(radius_mm))
    throw InvalidInputError(
        Str("Zernike fit radius must be 0 (automatic) or more, got ", radius_mm, " mm"));
}

double ZernikeFit::Coefficient(int j) const {
  return j >= 0 && j < static_cast<int>(coefficients.size()) ? coefficients[j] : 0.0;
}

double ZernikeFit::Evaluate(double x_mm, double y_mm) const {
  if (!(radius_mm > 0)) return 0.0;
  const double rho = std::hypot(x_mm, y_mm) / radius_mm;
  const double theta = std::atan2(y_mm, x_mm);
  double sum = 0.0;
  for (size_t j = 0; j < coefficients.size(); ++j)
    if (coefficients[j] != 0.0)
      sum += coefficients[j] * ZernikeValue(static_cast<int>(j), rho, theta);
  return sum;
}

namespace {

// The (terms + 1)-square triangular factor of [A | b] over the rows inside[first, first +
// count) (TSQR): the rows are filled block by block (in parallel when `parallel_rows`), each block
// stacked under the factor so far and factorised again, so that memory stays at a block (A itself
// is 0.5 GB at a million points and 66 terms). The factor [[R, z], [0, rho]] holds the fit: R x =
// z, |rho| the residual norm. R has A's column norms and A's pivoted QR in exact arithmetic, so
// its pivoted QR decides the rank and the condition as A's would.
constexpr size_t kBlockRows = 8192;
constexpr size_t kGroupRows = 16 * kBlockRows;  // GroupedTsqr's groups
Eigen::MatrixXd TriangularFactor(const ZernikeRows& rows, const std::vector<Vec2>& xy_mm,
                                 const std::vector<double>& values,
                                 const std::vector<size_t>& inside, size_t first_row, size_t count,
                                 double radius_mm, bool parallel_rows) {
  const Eigen::Index n = rows.Terms();
  Eigen::MatrixXd stacked =
      Eigen::MatrixXd::Zero(n + 1 + static_cast<Eigen::Index>(std::min(count, kBlockRows)), n + 1);
  for (size_t first = first_row; first < first_row + count; first += kBlockRows) {
    const size_t m = std::min(first_row + count - first, kBlockRows);
    Eigen::Block<Eigen::MatrixXd> block = stacked.middleRows(n + 1, static_cast<Eigen::Index>(m));
    const auto fill = [&](size_t begin, size_t end) {
      for (size_t r = begin; r < end; ++r) {
        rows.Fill(xy_mm[inside[first + r]] / radius_mm, block, static_cast<Eigen::Index>(r));
        block(static_cast<Eigen::Index>(r), n) = values[inside[first + r]];
      }
    };
    if (parallel_rows) ParallelFor(m, fill);
    else fill(0, m);
    const Eigen::Index height = n + 1 + static_cast<Eigen::Index>(m);
    auto top = stacked.topRows(height);
    Eigen::Ref<Eigen::MatrixXd> in_place(top);
    const Eigen::HouseholderQR<Eigen::Ref<Eigen::MatrixXd>> factor(in_place);
    stacked.topRows(n + 1) = stacked.topRows(n + 1).triangularView<Eigen::Upper>();
  }
  return stacked.topRows(n + 1);
}

// The same factor from the Gram matrix of [A | b] (BlockedGramFactor: its Cholesky factor is the
// triangular factor up to row signs), 1.0 s of a million-point check's Zernike fit as TSQR;
// squaring the condition is harmless for a basis orthogonal over the disc. nullopt also where the
// residual is too small to be told from the Gram's rounding: then TSQR decides.
std::optional<Eigen::MatrixXd> GramFactor(const ZernikeRows& rows, const std::vector<Vec2>& xy_mm,
                                          const std::vector<double>& values,
                                          const std::vector<size_t>& inside, double radius_mm) {
  const Eigen::Index n = rows.Terms();
  std::optional<Eigen::MatrixXd> factor = BlockedGramFactor(
      inside.size(), n + 1, n, [&](size_t first, size_t count, RowBlock& block) {
        for (size_t r = 0; r < count; ++r) {
          rows.Fill(xy_mm[inside[first + r]] / radius_mm, block, static_cast<Eigen::Index>(r));
          block(static_cast<Eigen::Index>(r), n) = values[inside[first + r]];
        }
      });
  if (!factor) return std::nullopt;
  const double b2 = factor->col(n).squaredNorm();  // b'b: the last column's norm in the factor
  if (!((*factor)(n, n) * (*factor)(n, n) >= 1e-8 * b2)) return std::nullopt;
  return factor;
}

// TSQR over groups of 16 blocks, each factorised on its own, on all cores, their factors then
// merged in order the same way (the groups are fixed by the row count, not the thread count, so
// the result is the same on any machine; up to 131 072 points, one group: TriangularFactor alone).
Eigen::MatrixXd GroupedTsqr(const ZernikeRows& rows, const std::vector<Vec2>& xy_mm,
                            const std::vector<double>& values, const std::vector<size_t>& inside,
                            double radius_mm) {
  const Eigen::Index n = rows.Terms();
  const size_t groups = (inside.size() + kGroupRows - 1) / kGroupRows;
  std::vector<Eigen::MatrixXd> factors(groups);
  ParallelFor(groups, [&](size_t begin, size_t end) {
    for (size_t g = begin; g < end; ++g) {
      const size_t first = g * kGroupRows;
      factors[g] = TriangularFactor(rows, xy_mm, values, inside, first,
                                    std::min(inside.size() - first, kGroupRows), radius_mm,
                                    /*parallel_rows=*/groups == 1);
    }
  }, {.chunk = 1});
  Eigen::MatrixXd stacked = std::move(factors.front());
  for (size_t g = 1; g < groups; ++g) {
    Eigen::MatrixXd pair(2 * (n + 1), n + 1);
    pair << stacked, factors[g];
    const Eigen::HouseholderQR<Eigen::Ref<Eigen::MatrixXd>> factor(pair);
    stacked = pair.topRows(n + 1).triangularView<Eigen::Upper>();
  }
  return stacked;
}

}  // namespace

std::optional<Eigen::MatrixXd> BlockedGramFactor(size_t rows, Eigen::Index cols,
                                                 Eigen::Index judged, const RowBlockFill& fill) {
  const size_t blocks = (rows + kBlockRows - 1) / kBlockRows;
  std::vector<Eigen::MatrixXd> grams(blocks);
  ParallelFor(blocks, [&](size_t begin, size_t end) {
    RowBlock block(static_cast<Eigen::Index>(kBlockRows), cols);
    for (size_t k = begin; k < end; ++k) {
      const size_t first = k * kBlockRows, m = std::min(rows - first, kBlockRows);
      fill(first, m, block);
      grams[k] = Eigen::MatrixXd::Zero(cols, cols);
      grams[k].selfadjointView<Eigen::Lower>().rankUpdate(
          block.topRows(static_cast<Eigen::Index>(m)).transpose());
    }
  }, {.chunk = 1});
  Eigen::MatrixXd gram = Eigen::MatrixXd::Zero(cols, cols);
  for (const Eigen::MatrixXd& g : grams) gram += g;  // in block order: the same on any machine
  const Eigen::LLT<Eigen::MatrixXd> llt(gram.selfadjointView<Eigen::Lower>());
  if (llt.info() != Eigen::Success) return std::nullopt;
  Eigen::MatrixXd factor = llt.matrixU();
  const Eigen::VectorXd diag = factor.diagonal().head(judged).cwiseAbs();
  if (!(diag.minCoeff() > 0) || diag.maxCoeff() > 1e4 * diag.minCoeff()) return std::nullopt;
  return factor;
}

std::optional<Eigen::VectorXd> SolveTallLeastSquares(size_t rows, Eigen::Index cols,
                                                     const TallRow& row, TallFallback fallback) {
  constexpr size_t kGramRows = 131072;
  if (rows > kGramRows) {
    const std::optional<Eigen::MatrixXd> factor = BlockedGramFactor(
        rows, cols + 1, cols, [&](size_t first, size_t count, RowBlock& block) {
          for (size_t r = 0; r < count; ++r) {
            double* a = block.row(static_cast<Eigen::Index>(r)).data();
            a[cols] = row(first + r, a);
          }
        });
    if (factor)  // [[R, z], [0, rho]] of [A | b]: R x = z
      return Eigen::VectorXd(factor->topLeftCorner(cols, cols).triangularView<Eigen::Upper>().solve(
          factor->col(cols).head(cols)));
  }
  if (fallback == TallFallback::kNone) return std::nullopt;
  Eigen::MatrixXd a(static_cast<Eigen::Index>(rows), cols);
  Eigen::VectorXd b(static_cast<Eigen::Index>(rows));
  std::vector<double> buffer(static_cast<size_t>(cols));
  for (size_t r = 0; r < rows; ++r) {
    b(static_cast<Eigen::Index>(r)) = row(r, buffer.data());
    for (Eigen::Index c = 0; c < cols; ++c) a(static_cast<Eigen::Index>(r), c) = buffer[static_cast<size_t>(c)];
  }
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(a);
  if (qr.rank() < cols && fallback == TallFallback::kDetermined) return std::nullopt;
  return Eigen::VectorXd(qr.solve(b));
}

ZernikeFit FitZernike(const std::vector<Vec2>& xy_mm,
                      const std::vector<double>& values,
                      const ZernikeFitOptions& options) {
  options.Validate();
  if (xy_mm.size() != values.size())
    throw InvalidInputError(
        Str("Zernike fit: ", xy_mm.size(), " points but ", values.size(), " values"));
  ZernikeFit fit;
  fit.order = options.order;
  fit.radius_mm = options.radius_mm;
  if (fit.radius_mm == 0.0)
    for (const Vec2& p : xy_mm) fit.radius_mm = std::max(fit.radius_mm, p.norm());
  const int terms = ZernikeTermCount(options.order);
  std::vector<size_t> inside;
  for (size_t i = 0; i < xy_mm.size(); ++i) {
    if (!std::isfinite(values[i]) || !xy_mm[i].allFinite())
      throw InvalidInputError(Str("Zernike fit: point ", i, " is not finite"));
    if (xy_mm[i].norm() <= fit.radius_mm * (1 + 1e-9))
      inside.push_back(i);
    else
      ++fit.excluded_outside_radius;
  }
  fit.count = inside.size();
  if (!(fit.radius_mm > 0) || static_cast<int>(inside.size()) < terms)
    throw InvalidInputError(Str("Zernike fit: ", inside.size(), " points within ", fit.radius_mm,
                                " mm, fewer than the ", terms, " terms of radial order ",
                                options.order));
  // Least squares through the triangular factor of [A | b]: from the Gram matrix where that is
  // well conditioned, else by TSQR.
  const Eigen::Index n = terms;
  const ZernikeRows rows(options.order);
  // (Up to kGroupRows points, TSQR alone: what a tactile lens gets, to the last bit as before.)
  std::optional<Eigen::MatrixXd> gram_factor;
  if (inside.size() > kGroupRows) gram_factor = GramFactor(rows, xy_mm, values, inside, fit.radius_mm);
  Eigen::MatrixXd stacked =
      gram_factor ? std::move(*gram_factor) : GroupedTsqr(rows, xy_mm, values, inside, fit.radius_mm);
  const Eigen::MatrixXd r_factor = stacked.topLeftCorner(n, n);
  const Eigen::VectorXd z = stacked.col(n).head(n);
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(r_factor);
  const Eigen::VectorXd diag = qr.matrixR().diagonal().cwiseAbs();
  fit.condition_estimate = diag.minCoeff() > 0 ? diag.maxCoeff() / diag.minCoeff() : INFINITY;
  if (qr.rank() < terms || fit.condition_estimate > 1e8)
    throw InvalidInputError(Str("Zernike fit: the ", inside.size(), " points within ",
                                fit.radius_mm, " mm do not determine the ", terms,
                                " terms of radial order ", options.order,
                                " (not spread over the disk); use a lower order"));
  const Eigen::VectorXd c = qr.solve(z);
  fit.coefficients.assign(c.data(), c.data() + c.size());
  fit.residual_rms = std::abs(stacked(n, n)) / std::sqrt(static_cast<double>(inside.size()));
  return fit;
}

}  // namespace lensqc
