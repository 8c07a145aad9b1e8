// Text on the report images (reports/ only). OpenCV's Hershey font draws ASCII only; lensqc's
// labels need two more signs, drawn here as strokes of their own: "µ" (U+00B5, as in µm) as a
// 'u' with a descender on its left stem, "°" (U+00B0) as a small ring. Any other byte outside
// ASCII is drawn as '?'.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>  // the Hershey font names
#include <string_view>

namespace lensqc::reports {

inline constexpr int kReportFont = cv::FONT_HERSHEY_SIMPLEX;

// Draws `text` with its baseline's left end at `at`.
void DrawLabel(cv::Mat& img, std::string_view text, cv::Point at, double scale,
              const cv::Scalar& colour, int thickness = 1);

// Width in pixels that DrawText takes for `text`.
int LabelWidth(std::string_view text, double scale, int thickness = 1);

}  // namespace lensqc::reports
