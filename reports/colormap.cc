#include "reports/colormap.h"

#include <algorithm>
#include <array>
#include <cmath>

namespace lensqc::reports {
namespace {

// Viridis at 9 evenly spaced stops (matplotlib's table, sampled).
constexpr std::array<std::array<double, 3>, 9> kViridis = {{{0.267, 0.005, 0.329},
                                                           {0.282, 0.141, 0.458},
                                                           {0.254, 0.265, 0.530},
                                                           {0.207, 0.372, 0.553},
                                                           {0.164, 0.471, 0.558},
                                                           {0.128, 0.567, 0.551},
                                                           {0.135, 0.659, 0.518},
                                                           {0.267, 0.749, 0.441},
                                                           {0.993, 0.906, 0.144}}};
// ColorBrewer RdBu, 11 classes, reversed so that low values are blue.
constexpr std::array<std::array<double, 3>, 11> kRdBu = {{{0.020, 0.188, 0.380},
                                                         {0.129, 0.400, 0.675},
                                                         {0.263, 0.576, 0.765},
                                                         {0.573, 0.773, 0.871},
                                                         {0.820, 0.898, 0.941},
                                                         {0.969, 0.969, 0.969},
                                                         {0.992, 0.859, 0.780},
                                                         {0.957, 0.647, 0.510},
                                                         {0.839, 0.376, 0.302},
                                                         {0.698, 0.094, 0.169},
                                                         {0.404, 0.000, 0.122}}};

template <size_t N>
Rgb Interpolate(const std::array<std::array<double, 3>, N>& table, double t) {
  t = std::clamp(std::isfinite(t) ? t : 0.0, 0.0, 1.0) * (N - 1);
  const size_t i = std::min(static_cast<size_t>(t), N - 2);
  const double f = t - static_cast<double>(i);
  // Rounded to nearest as lround does (the values lie in [0, 255]), without its library call:
  // a report's maps colour some 800 000 pixels.
  auto channel = [&](int c) {
    return static_cast<uint8_t>(255.0 * ((1 - f) * table[i][c] + f * table[i + 1][c]) + 0.5);
  };
  return Rgb{channel(0), channel(1), channel(2)};
}

}  // namespace

Rgb VerdictRgb(Verdict verdict) {
  switch (verdict) {
    case Verdict::kPass: return {0, 128, 64};
    case Verdict::kFail: return {190, 30, 30};
    case Verdict::kIndeterminate: return {200, 130, 0};
    case Verdict::kError: break;
  }
  return {90, 90, 90};
}

Rgb PaletteColor(Palette palette, double t) {
  return palette == Palette::kViridis ? Interpolate(kViridis, t) : Interpolate(kRdBu, t);
}

ValueRange CommonRange(const std::vector<const std::vector<double>*>& fields, double clip_percent,
                       bool symmetric, double min_span) {
  std::vector<double> all;
  for (const auto* f : fields)
    if (f)
      for (double v : *f)
        if (std::isfinite(v)) all.push_back(v);
  ValueRange r{0.0, 0.0};
  if (!all.empty()) {
    // The clip-th smallest and largest values (two selections, not a sort of a scan's million).
    const size_t clip = static_cast<size_t>(all.size() * std::clamp(clip_percent, 0.0, 49.0) / 100);
    const auto lo = all.begin() + static_cast<std::ptrdiff_t>(clip);
    const auto hi = all.end() - 1 - static_cast<std::ptrdiff_t>(clip);
    std::nth_element(all.begin(), lo, all.end());
    if (hi > lo) std::nth_element(lo + 1, hi, all.end());  // among those at or above *lo
    r = {*lo, *hi};
  }
  if (symmetric) {
    const double m = std::max(std::abs(r.min), std::abs(r.max));
    r = {-m, m};
  }
  if (r.max - r.min < min_span) {
    const double c = symmetric ? 0.0 : 0.5 * (r.min + r.max);
    r = {c - 0.5 * min_span, c + 0.5 * min_span};
  }
  return r;
}

double IsoLineStep(double span, double noise, double least_count) {
  constexpr int kMaxLines = 10;
  constexpr double kMinStepNoises = 3.0, kMinSpanNoises = 10.0;
  noise = std::max({0.0, noise, least_count});
  if (!std::isfinite(span) || !std::isfinite(noise) || !(span > 0) || span < kMinSpanNoises * noise)
    return 0.0;
  const double least = std::max(span / kMaxLines, kMinStepNoises * noise);
  const double p = std::pow(10.0, std::floor(std::log10(least)));
  for (double m : {1.0, 2.0, 5.0})
    if (m * p >= least * (1 - 1e-12)) return m * p;
  return 10 * p;
}

std::vector<double> NiceTicks(const ValueRange& range, int approximate_count) {
  const double span = range.max - range.min;
  if (!(span > 0) || approximate_count < 1) return {range.min};
  const double raw = span / approximate_count;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  double step = 10 * p;
  for (double m : {1.0, 2.0, 2.5, 5.0})
    if (m * p >= raw) {
      step = m * p;
      break;
    }
  // A step below the values' resolution (a span of a few ulps, as the mean of equal values
  // gives) would never advance: one tick then, never an endless list.
  const double first = std::ceil(range.min / step - 1e-9) * step;
  if (!(first + step > first) || span < 1e-12 * std::max(std::abs(range.min), std::abs(range.max)))
    return {range.min};
  std::vector<double> ticks;
  for (double v = first; v <= range.max + 1e-9 * step && ticks.size() <= 4u * approximate_count + 2;
       v += step)
    ticks.push_back(std::abs(v) < 1e-12 * step ? 0.0 : v);
  return ticks;
}

}  // namespace lensqc::reports
