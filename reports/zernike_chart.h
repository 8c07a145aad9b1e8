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
