// Zernike decomposition of a form error over a circular aperture, in the ophthalmic convention of
// ANSI Z80.28 / ISO 24157 (the OSA single index j), and the series it fits.
//
// Convention (docs/form.md):
// - Polar coordinates in the design frame: rho = r / R with r = sqrt(x^2 + y^2) and R the fit
//   radius; theta = atan2(y, x), counter-clockwise from +x seen from +z (the measured side).
// - Z_j = N_n^m R_n^|m|(rho) cos(m theta) for m >= 0 and N_n^m R_n^|m|(rho) sin(|m| theta) for
//   m < 0, N_n^m = sqrt(2 (n + 1) / (1 + delta_m0)): orthonormal on the unit disk (the mean of
//   Z_j Z_k over the disk is delta_jk), so c_j is the RMS contribution of term j.
// - j = (n (n + 2) + m) / 2, n = 0..order, m = -n, -n + 2, ..., n: order 8 is 45 terms.
//   j = 1 is Z(1,-1) = 2 rho sin(theta) = 2 y / R (tilt about x, "tilt y"), j = 4 defocus
//   sqrt(3) (2 rho^2 - 1), j = 5 Z(2,2) = sqrt(6) rho^2 cos(2 theta).
// The coefficients are in the unit of the values fitted (µm for deviations).
#pragma once

#include <cmath>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/geometry.h"

namespace lensqc {

inline constexpr const char* kZernikeOrdering = "ANSI Z80.28 / OSA single index j";
inline constexpr const char* kZernikeNormalisation = "orthonormal on the unit disk";

// The (n, m) of OSA index j, and back. Throw InvalidInputError for j < 0 or an invalid (n, m).
struct ZernikeIndex {
  int n = 0;  // radial order
  int m = 0;  // azimuthal frequency, negative for the sin terms
};
ZernikeIndex ZernikeNm(int j);
int ZernikeJ(int n, int m);
// Number of terms up to radial order n: (n + 1) (n + 2) / 2.
int ZernikeTermCount(int order);

// The radial polynomial R_n^|m|(rho) (n - |m| even, 0 <= |m| <= n), unnormalised: R_n^m(1) = 1.
double ZernikeRadial(int n, int m, double rho);
// Least squares of a scanner's tall systems (the Zernike and the ISO 10110-5 fits): the upper
// Cholesky factor of the Gram matrix of the `rows` x `cols` matrix M, summed over fixed blocks
// of 8 192 rows on all cores (`fill(first, count, block)` writes rows [first, first + count) of
// M into the top rows of `block`, which has 8 192 rows and `cols` columns, row-major: a point's
// row is filled in one place, not across `cols` pages) in block order, so the
// same on any machine: a rank update is matrix-matrix work, where Householder steps on a few
// dozen columns are matrix-vector work. For M = [A | b] the factor is [[R, z], [0, rho]]: R x = z
// solves the least squares, |rho| is the residual norm. nullopt where the Cholesky fails or the
// factor's first `judged` diagonal entries span more than a factor 1e4 (the points not spread
// over the aperture): then a QR decides.
using RowBlock = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowBlockFill = std::function<void(size_t first, size_t count, RowBlock& block)>;
std::optional<Eigen::MatrixXd> BlockedGramFactor(size_t rows, Eigen::Index cols,
                                                 Eigen::Index judged, const RowBlockFill& fill);

// The least-squares x of a tall system A x = b given row by row (`row(r, a)` writes row r of A,
// `cols` values, into a and returns b_r; it may be called from several threads at once): beyond
// 131 072 rows through BlockedGramFactor, the rows made on the fly and none held (a scanner's
// million rows of a few columns were a matrix of tens of MB and its QR's copy); at or below
// that, or where the Gram's factor is singular or its condition exceeds 1e4, a pivoted QR of the
// whole matrix, as `fallback` says.
using TallRow = std::function<double(size_t r, double* a)>;
enum class TallFallback {
  kDetermined,     // the QR's solution; nullopt where it finds the rank below `cols`
  kBasicSolution,  // the QR's solution, its basic solution where the rank is below `cols`
  kNone,           // no QR: nullopt (the caller decides)
};
std::optional<Eigen::VectorXd> SolveTallLeastSquares(
    size_t rows, Eigen::Index cols, const TallRow& row,
    TallFallback fallback = TallFallback::kDetermined);

// ZernikeRadial(n, m, .) with its sum's coefficients worked out once, for the many points of a
// fit (the same value to rounding: the powers of rho by products rather than pow).
class ZernikeRadialSum {
 public:
  ZernikeRadialSum(int n, int m);
  double operator()(double rho) const {  // the powers of rho by products, lowest first
    if (terms_.empty()) return 0.0;
    double sum = 0.0, power = std::pow(rho, terms_.front().second);
    int at = terms_.front().second;
    for (const auto& [c, k] : terms_) {
      for (; at < k; ++at) power *= rho;
      sum += c * power;
    }
    return sum;
  }

 private:
  std::vector<std::pair<double, int>> terms_;  // coefficient and power, by increasing power
};
// Z_j at (rho, theta) (any rho, the polynomial is extrapolated beyond 1).
double ZernikeValue(int j, double rho, double theta_rad);

// The term's name for reports, e.g. "defocus", "astigmatism 0°/90° (vertical)"; for terms without a
// common name "Z(n,m)". Key: the same as an identifier for JSON and CSV columns ("defocus",
// "astigmatism_vertical", ...; "z_n_m" / "z_n_minus_m" without a common name).
std::string ZernikeName(int j);
std::string ZernikeKey(int j);
// True if the term has a common name (j 0..14, and the secondary and tertiary spherical terms).
bool ZernikeIsNamed(int j);

struct ZernikeFitOptions {
  int order = 8;           // highest radial order n fitted (0..20); 8 gives 45 terms
  double radius_mm = 0.0;  // fit radius R (> 0); 0: the largest radius among the points
  // Validates; throws InvalidInputError naming the option as the user types it.
  void Validate() const;
};

struct ZernikeFit {
  std::string ordering = kZernikeOrdering;
  std::string normalisation = kZernikeNormalisation;
  double radius_mm = 0.0;              // R the coordinates were normalised by
  int order = 0;                       // highest radial order fitted
  std::vector<double> coefficients;    // c_0 .. c_{J-1}, the unit of the values (µm)
  double residual_rms = 0.0;           // RMS of value - series over the points fitted
  size_t count = 0;                    // points fitted (within R)
  size_t excluded_outside_radius = 0;  // points beyond R (not fitted)
  double condition_estimate = 0.0;     // max/min |diagonal of R| of the pivoted QR (1 ideal)

  // The fitted series at design (x, y) in mm; beyond R it is the polynomial extrapolated.
  double Evaluate(double x_mm, double y_mm) const;
  // Coefficient j, 0 when j is beyond the fitted terms.
  double Coefficient(int j) const;
};

// Least-squares fit of values[i] at design (x, y) = xy_mm[i] by the Zernike terms up to
// options.order over the disk of radius R, solved by column-pivoting Householder QR of the design
// matrix. Points beyond R (1e-9 relative slack) are not fitted and are counted. Throws
// InvalidInputError if the sizes differ, a value is not finite, fewer points than terms lie
// within R, or the points do not determine every term (rank deficient: not spread over the disk).
ZernikeFit FitZernike(const std::vector<Vec2>& xy_mm,
                      const std::vector<double>& values,
                      const ZernikeFitOptions& options = {});

}  // namespace lensqc
