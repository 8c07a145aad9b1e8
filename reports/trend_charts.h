// The charts of `lensqc trend` (issue 19): an individuals / moving-range control chart per group
// and criterion, and the yield per day with the reasons for failure. Drawn with OpenCV (which
// stays out of this header), written as PNG atomically. Text is ASCII (OpenCV's Hershey fonts
// have no µ or °).
#pragma once

#include <cstddef>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "core/spc.h"
#include "core/verdict.h"

namespace lensqc::reports {

struct ControlChartPlot {
  std::string title;  // "pv_um  -  design s1/design.step"
  std::string unit;   // of the values, for the axis: "um", "D", "mm", "deg" or ""
  spc::IndividualsChart chart;
  double usl = std::numeric_limits<double>::quiet_NaN();  // tolerance drawn; NaN: none
  double lsl = std::numeric_limits<double>::quiet_NaN();
  std::string first_label, last_label;  // under the first and last point (their days)
};

// What a chart of `chart` says besides its points: why it has no limits (one lens) or why they
// coincide with the centre line (every value equal); "" otherwise.
std::string ChartNote(const spc::IndividualsChart& chart);

// I chart above, MR chart below: points joined in order, centre lines, control limits (dashed),
// the tolerance (solid, labelled USL / LSL; a limit far off the data's scale is named at the
// edge instead of drawn), points that break a rule in red with a legend of the counts.
// width 400..4096, height 300..4096 px. Returns where each point of the I chart is drawn (pixels
// of the PNG, in the chart's order), for a page's hover titles over the picture. Throws
// InvalidInputError for a size out of range or an empty chart, IoError if the file cannot be
// written.
struct ChartPointPx {
  int x = 0, y = 0;
};
std::vector<ChartPointPx> WriteControlChartPng(const ControlChartPlot& plot,
                          int width_px,
                          int height_px,
                          const std::filesystem::path& png_path);

struct YieldBar {
  std::string label;  // the day, "2026-12-15"
  size_t pass = 0, indeterminate = 0, fail = 0, error = 0;
};

struct ReasonBar {
  std::string label;    // ASCII reason
  Verdict verdict = Verdict::kFail;  // fail, indeterminate or error: the bar's colour
  size_t lenses = 0;
};

struct YieldChart {
  std::string title = "Yield per day and reasons for failure";
  std::vector<YieldBar> days;      // left to right
  std::vector<ReasonBar> reasons;  // top to bottom (the first few are drawn)
};

// Stacked bars per day (pass, indeterminate, fail, error) with the day's yield (pass share) as a
// line on a 0..100 % axis, and below them horizontal bars of the most frequent reasons.
// Sizes and errors as WriteControlChartPng.
void WriteYieldChartPng(const YieldChart& chart,
                        int width_px,
                        int height_px,
                        const std::filesystem::path& png_path);

}  // namespace lensqc::reports
