#include "core/statistics.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace lensqc {

double Median(std::vector<double> values) {
  return MedianInPlace(values.data(), values.data() + values.size());
}

double MedianInPlace(double* first, double* last) {
  if (first == last) return std::numeric_limits<double>::quiet_NaN();
  double* mid = first + (last - first) / 2;
  std::nth_element(first, mid, last);
  return *mid;
}

double Quantile(std::vector<double> values, double q) {
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  const size_t i =
      std::min(values.size() - 1, static_cast<size_t>(std::ceil(q * values.size())) - (q > 0));
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(i), values.end());
  return values[i];
}

double MadSigma(const std::vector<double>& values, double* median_out) {
  const double med = Median(values);
  if (median_out) *median_out = med;
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::vector<double> deviations(values.size());
  for (size_t i = 0; i < values.size(); ++i) deviations[i] = std::abs(values[i] - med);
  return kMadToSigma * Median(std::move(deviations));
}

}  // namespace lensqc
