// Statistical process control over a series of individual measurements (one value per lens, in
// production order): the individuals and moving-range (I-MR) chart with its control limits, the
// two run rules the trend report marks, and process capability against a one- or two-sided
// tolerance. Pure arithmetic over plain vectors, so every figure has a known-answer test.
#pragma once

#include <cstddef>
#include <limits>
#include <vector>

namespace lensqc::spc {

// Constants of the moving range of two consecutive points (subgroup size 2).
inline constexpr double kD2 = 1.128;  // d2: sigma = MR-bar / d2
inline constexpr double kE2 = 2.66;   // 3 / d2: individuals limits = mean +- E2 * MR-bar
inline constexpr double kD4 = 3.267;  // D4: upper limit of the moving range = D4 * MR-bar

// An individuals chart and its moving-range chart. With fewer than two values the moving range
// and every limit are NaN (the centre line is the one value's own, or NaN with none).
struct IndividualsChart {
  std::vector<double> values;         // the points, in order
  std::vector<double> moving_ranges;  // |x[i] - x[i-1]|, one fewer than values
  double centre = std::numeric_limits<double>::quiet_NaN();        // mean of the values
  double mr_bar = std::numeric_limits<double>::quiet_NaN();        // mean moving range
  double sigma_within = std::numeric_limits<double>::quiet_NaN();  // MR-bar / d2
  double ucl = std::numeric_limits<double>::quiet_NaN();           // centre + E2 * MR-bar
  double lcl = std::numeric_limits<double>::quiet_NaN();           // centre - E2 * MR-bar
  // D4 * MR-bar (the MR chart's LCL is 0).
  double mr_ucl = std::numeric_limits<double>::quiet_NaN();
  // The run rules, per point (same length as values): a point outside [lcl, ucl] (beyond 3
  // sigma), and a point that is the 8th or later of consecutive points strictly on one side of
  // the centre line (a point on the line ends a run).
  std::vector<bool> beyond_limits;
  std::vector<bool> run_of_eight;
  // Per moving range: above mr_ucl.
  std::vector<bool> mr_beyond_limit;

  // Points that break a rule (either rule counted once).
  size_t RuleBreaks() const;
};

// The chart of `values` (finite numbers; the caller filters). Throws InvalidInputError for a
// value that is not finite.
IndividualsChart MakeIndividualsChart(const std::vector<double>& values);

// The run-of-eight rule alone: true for each point that is the `run_length`-th or later of
// consecutive points strictly on one side of `centre`.
std::vector<bool> RunsOnOneSide(const std::vector<double>& values,
                                double centre,
                                size_t run_length = 8);

// A tolerance: NaN for a side without a limit. PV, RMS and |power deviation| P95 are upper-only.
struct Specification {
  double lsl = std::numeric_limits<double>::quiet_NaN();  // lower specification limit
  double usl = std::numeric_limits<double>::quiet_NaN();  // upper specification limit

  bool Any() const;
  bool TwoSided() const;
};

// Capability of a series against `spec`. Cp and Cpk use the within sigma MR-bar / d2 of the
// series in its order, Pp and Ppk the overall sample standard deviation s (n - 1). Cp and Pp
// need both limits (NaN for a one-sided tolerance); Cpk = min((USL - mean), (mean - LSL)) / 3
// sigma over the limits there are. With fewer than `min_n` values, no limit, or a sigma of zero
// the indices are NaN; n, mean and s are given from one value on (s from two).
struct Capability {
  size_t n = 0;
  double mean = std::numeric_limits<double>::quiet_NaN();
  double s = std::numeric_limits<double>::quiet_NaN();             // overall, n - 1
  double sigma_within = std::numeric_limits<double>::quiet_NaN();  // MR-bar / d2
  double cp = std::numeric_limits<double>::quiet_NaN();
  double cpk = std::numeric_limits<double>::quiet_NaN();
  double pp = std::numeric_limits<double>::quiet_NaN();
  double ppk = std::numeric_limits<double>::quiet_NaN();
  bool enough = false;  // n >= min_n: the indices were computed (where a limit exists)
};

// Throws InvalidInputError for a value that is not finite or min_n < 2.
Capability ComputeCapability(const std::vector<double>& values,
                             const Specification& spec,
                             size_t min_n = 25);

}  // namespace lensqc::spc
