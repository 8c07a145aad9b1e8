#include "core/spc.h"

#include <algorithm>
#include <cmath>
#include <string>

#include "core/errors.h"

namespace lensqc::spc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

void RequireFinite(const std::vector<double>& values, const char* what) {
  for (size_t i = 0; i < values.size(); ++i)
    if (!std::isfinite(values[i]))
      throw InvalidInputError(std::string(what) + ": value " + std::to_string(i + 1) +
                              " is not a finite number");
}

double Mean(const std::vector<double>& v) {
  if (v.empty()) return kNaN;
  double sum = 0;
  for (double x : v) sum += x;
  return sum / static_cast<double>(v.size());
}

// Sample standard deviation (n - 1); NaN below two values. Two passes for accuracy.
double SampleSd(const std::vector<double>& v, double mean) {
  if (v.size() < 2) return kNaN;
  double ss = 0;
  for (double x : v) ss += (x - mean) * (x - mean);
  return std::sqrt(ss / static_cast<double>(v.size() - 1));
}

std::vector<double> MovingRanges(const std::vector<double>& v) {
  std::vector<double> mr;
  for (size_t i = 1; i < v.size(); ++i) mr.push_back(std::abs(v[i] - v[i - 1]));
  return mr;
}

// min over the sides there are of the distance to the limit in units of 3 sigma.
double Kindex(double mean, double sigma, const Specification& spec) {
  if (!(sigma > 0) || !spec.Any()) return kNaN;
  double k = std::numeric_limits<double>::infinity();
  if (std::isfinite(spec.usl)) k = std::min(k, (spec.usl - mean) / (3 * sigma));
  if (std::isfinite(spec.lsl)) k = std::min(k, (mean - spec.lsl) / (3 * sigma));
  return k;
}

double Pindex(double sigma, const Specification& spec) {
  if (!(sigma > 0) || !spec.TwoSided()) return kNaN;
  return (spec.usl - spec.lsl) / (6 * sigma);
}

}  // namespace

size_t IndividualsChart::RuleBreaks() const {
  size_t n = 0;
  for (size_t i = 0; i < values.size(); ++i) n += (beyond_limits[i] || run_of_eight[i]) ? 1 : 0;
  return n;
}

std::vector<bool> RunsOnOneSide(const std::vector<double>& values,
                                double centre,
                                size_t run_length) {
  std::vector<bool> out(values.size(), false);
  int side = 0;    // +1 above, -1 below, 0 on the line
  size_t run = 0;  // length of the current run on `side`
  for (size_t i = 0; i < values.size(); ++i) {
    const int s = values[i] > centre ? 1 : values[i] < centre ? -1 : 0;
    run = (s != 0 && s == side) ? run + 1 : (s != 0 ? 1 : 0);
    side = s;
    out[i] = run >= run_length;
  }
  return out;
}

IndividualsChart MakeIndividualsChart(const std::vector<double>& values) {
  RequireFinite(values, "individuals chart");
  IndividualsChart c;
  c.values = values;
  c.moving_ranges = MovingRanges(values);
  c.centre = Mean(values);
  c.beyond_limits.assign(values.size(), false);
  c.run_of_eight = RunsOnOneSide(values, c.centre);
  c.mr_beyond_limit.assign(c.moving_ranges.size(), false);
  if (values.size() < 2) return c;
  c.mr_bar = Mean(c.moving_ranges);
  c.sigma_within = c.mr_bar / kD2;
  c.ucl = c.centre + kE2 * c.mr_bar;
  c.lcl = c.centre - kE2 * c.mr_bar;
  c.mr_ucl = kD4 * c.mr_bar;
  for (size_t i = 0; i < values.size(); ++i)
    c.beyond_limits[i] = values[i] > c.ucl || values[i] < c.lcl;
  for (size_t i = 0; i < c.moving_ranges.size(); ++i)
    c.mr_beyond_limit[i] = c.moving_ranges[i] > c.mr_ucl;
  return c;
}

bool Specification::Any() const { return std::isfinite(lsl) || std::isfinite(usl); }
bool Specification::TwoSided() const { return std::isfinite(lsl) && std::isfinite(usl); }

Capability ComputeCapability(const std::vector<double>& values,
                             const Specification& spec,
                             size_t min_n) {
  RequireFinite(values, "capability");
  if (min_n < 2) throw InvalidInputError("capability: the least count must be at least 2");
  Capability c;
  c.n = values.size();
  c.mean = Mean(values);
  c.s = SampleSd(values, c.mean);
  if (values.size() >= 2) c.sigma_within = Mean(MovingRanges(values)) / kD2;
  c.enough = c.n >= min_n;
  if (!c.enough) return c;
  c.cp = Pindex(c.sigma_within, spec);
  c.cpk = Kindex(c.mean, c.sigma_within, spec);
  c.pp = Pindex(c.s, spec);
  c.ppk = Kindex(c.mean, c.s, spec);
  return c;
}

}  // namespace lensqc::spc
