// Report text: the signs the Hershey font lacks are drawn as strokes of their own.
#include "reports/draw_text.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

namespace lensqc::reports {
namespace {

// Ink rows of one label drawn at baseline y = 40 on white: the lowest row with any ink.
int LowestInk(const std::string& text) {
  cv::Mat img(60, 120, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawLabel(img, text, {10, 40}, 0.8, cv::Scalar(0, 0, 0));
  int lowest = -1;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x)
      if (img.at<cv::Vec3b>(y, x)[0] < 128) lowest = y;
  return lowest;
}

TEST(DrawLabel, MicroIsAUWithADescenderAndTakesItsWidth) {
  // Measured piece by piece, a label may come out a pixel or two off the whole string's width.
  EXPECT_NEAR(LabelWidth("1.5 \xC2\xB5m", 0.5), LabelWidth("1.5 um", 0.5), 3);
  EXPECT_LE(LowestInk("um"), 41);               // a 'u' sits on the baseline
  EXPECT_GT(LowestInk("\xC2\xB5m"), 41 + 3);    // the micro sign reaches below it
}

TEST(DrawLabel, DegreeIsARingAboveAndOtherCharactersAreOneQuestionMark) {
  EXPECT_LT(LabelWidth("90\xC2\xB0", 0.5), LabelWidth("90o", 0.5));
  EXPECT_GT(LabelWidth("90\xC2\xB0", 0.5), LabelWidth("90", 0.5));
  EXPECT_NEAR(LabelWidth("a\xE2\x82\xAC" "b", 0.5), LabelWidth("a?b", 0.5), 3);  // the euro sign
  EXPECT_LT(LowestInk("\xC2\xB0"), 30);  // all above the baseline
}

}  // namespace
}  // namespace lensqc::reports
