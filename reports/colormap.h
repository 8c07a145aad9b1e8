// Colour scales for maps. Both are readable by colour-blind viewers: viridis (sequential) for
// power and curvature, ColorBrewer's RdBu (diverging, blue below zero, red above) for deviations.
#pragma once

#include <cstdint>
#include <vector>

#include "core/verdict.h"

namespace lensqc::reports {

enum class Palette {
  kViridis,    // sequential: dark blue (low) to yellow (high)
  kDiverging,  // ColorBrewer RdBu: blue (negative), white (zero), red (positive)
};

struct Rgb {
  uint8_t r = 0, g = 0, b = 0;
};

// The one colour of a verdict wherever it is drawn (report header, placement and reference-point
// tables): pass green, fail red, indeterminate amber, error grey.
Rgb VerdictRgb(Verdict verdict);

// Colour at t in [0, 1] (clamped).
Rgb PaletteColor(Palette palette, double t);

struct ValueRange {
  double min = 0.0;
  double max = 1.0;
};

// A range covering the finite values of all `fields` after clipping `clip_percent` % at each end
// (so one wild point does not wash out a map), widened to at least `min_span` and, if
// `symmetric`, made symmetric about zero. Used to put several maps on one common scale.
ValueRange CommonRange(const std::vector<const std::vector<double>*>& fields, double clip_percent,
                       bool symmetric, double min_span);

// The step of iso-lines over values that span `span` (their highest minus their lowest, in the
// map's unit) with a noise of `noise` (1 sigma, same unit; 0 for an exact field): the smallest 1, 2
// or 5 times a power of ten that gives at most 10 lines and is at least 3 noise, so lines are 4 to
// 10 apart over the span and never trace the noise; 0 (no lines) where the span is under 10 noise
// (flat relative to the noise), is not positive, or either is not finite. Range 0 to 12.6 D: 2 D.
// `least_count` (same unit) is the resolution the values mean anything to (the page prints powers
// to 0.001 D): the noise is taken as at least that, so a noise-free field whose values differ only
// in digits nobody reads (a jet fit's edge effects on an exact sphere, 0.0005 D) gets no lines.
double IsoLineStep(double span, double noise, double least_count = 0.0);

// Tick values at a "nice" step (1, 2, 2.5 or 5 times a power of ten) covering `range`; the
// range's minimum alone where the span is zero or below the values' resolution.
std::vector<double> NiceTicks(const ValueRange& range, int approximate_count);

}  // namespace lensqc::reports
