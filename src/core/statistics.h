// Robust statistics shared by every module: one median, one quantile, one MAD-based sigma.
#pragma once

#include <vector>

namespace lensqc {

// Scales the median absolute deviation to the standard deviation of a normal distribution
// (1 / Phi^-1(3/4)): for Gaussian data MadSigma estimates sigma.
inline constexpr double kMadToSigma = 1.4826;

// The median of `values`; for an even count the upper of the two middle values (always an element
// of the data, as the check's statistics, the triangulation spacing and the scan registration's
// sampling step have used it). NaN when empty. NaNs in the input are not filtered: callers pass
// finite values.
double Median(std::vector<double> values);
// The same median of [first, last), reordering it in place (a hot loop's small buffer, no copy).
double MedianInPlace(double* first, double* last);

// The value at quantile q in [0, 1] of `values` by nearest rank: the smallest element with at
// least a share q of the data at or below it (q = 0: the minimum). NaN when empty.
double Quantile(std::vector<double> values, double q);

// The robust standard deviation kMadToSigma * median(|v - median(v)|); NaN when empty. If
// `median_out` is given it receives median(v).
double MadSigma(const std::vector<double>& values, double* median_out = nullptr);

}  // namespace lensqc
