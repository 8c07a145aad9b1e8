// A bar chart of the low Zernike terms of a form error for the report: one horizontal bar per
// term, labelled "j  name", on a µm axis symmetric about zero (red above zero, blue below, the
// deviation map's colours). OpenCV draws it; this header names only the cv::Mat it draws into.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "core/zernike.h"

namespace cv {
class Mat;
}

namespace lensqc::reports {

struct ZernikeChartBar {
  std::string label;      // ASCII (OpenCV's fonts have no µ or °), e.g. "j4  defocus"
  double value_um = 0.0;  // the coefficient; NaN draws no bar
};

struct ZernikeChart {
  std::string title = "Zernike terms (ANSI Z80.28), \u00b5m";
  std::vector<ZernikeChartBar> bars;  // top to bottom
  double range_um = 0.0;  // axis from -range to +range; 0: a nice number above the largest |value|
};

// The chart of the fit's named terms (j 0..14, then 24 and 40 where fitted), labelled with
// ASCII versions of ZernikeName.
ZernikeChart MakeZernikeChart(const ZernikeFit& fit_um);

// Which of an axis's tick labels to draw, as indices in order: every k-th tick counted from the one
// at zero (index `zero`), k the smallest for which the labels, centred on their ticks
// (`centres_px`, `widths_px`), lie within [0, width_px] and at least `gap_px` apart; so the labels
// stay symmetric about zero on a narrow axis instead of the ones a left-to-right pass happens to
// keep (-0.100 and 0.050 of -0.1 .. 0.1). Where no such k leaves more than zero's label, the two
// end labels (the axis's extent), else zero's alone, else none.
std::vector<size_t> TickLabelsShown(const std::vector<int>& centres_px,
                                    const std::vector<int>& widths_px,
                                    size_t zero,
                                    int width_px,
                                    int gap_px);

// Draws the chart into the region (x, y, width, height) of an 8-bit 3-channel BGR image (the
// report page), over a white background. Throws InvalidInputError if the region lies outside the
// image, is smaller than 200 x 120 px, or the image is not 8-bit BGR.
void DrawZernikeChart(
    const ZernikeChart& chart, cv::Mat& image, int x, int y, int width, int height);

// The chart alone as a width x height PNG (200..4096 px each), written atomically. Throws
// InvalidInputError for a size out of range, IoError if the file cannot be written.
void WriteZernikeChartPng(const ZernikeChart& chart,
                          int width,
                          int height,
                          const std::filesystem::path& png_path);

}  // namespace lensqc::reports
