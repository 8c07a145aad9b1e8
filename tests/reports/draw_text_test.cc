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

// Ink rows of one label drawn at baseline y = 40 on white: the highest row with any ink.
int HighestInk(const std::string& text) {
  cv::Mat img(60, 120, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawLabel(img, text, {10, 40}, 0.8, cv::Scalar(0, 0, 0));
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x)
      if (img.at<cv::Vec3b>(y, x)[0] < 128) return y;
  return -1;
}

TEST(DrawLabel, AnEmDashIsADashAnMWideNotAQuestionMark) {
  EXPECT_EQ(LabelWidth("\u2014", 0.5), LabelWidth("M", 0.5));
  EXPECT_NE(LabelWidth("\u2014", 0.5), LabelWidth("?", 0.5));
  // A stroke between the baseline and the top of an 'x', which a '?' is not.
  EXPECT_GT(HighestInk("\u2014"), HighestInk("x"));
  EXPECT_LT(LowestInk("\u2014"), 40);
  EXPECT_LT(HighestInk("?"), HighestInk("x"));
}

}  // namespace
}  // namespace lensqc::reports

namespace lensqc::reports {
namespace {

TEST(WrapLabel, TextThatFitsIsOneLineUnchanged) {
  const std::string text = "a  b   c";
  const auto lines = WrapLabel(text, 1000, 0.5);
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0], text);
  EXPECT_EQ(WrapLabel("", 10, 0.5), std::vector<std::string>{""});
}

TEST(WrapLabel, LongTextBreaksAtSpacesWithinTheWidthAndLosesNothing) {
  const std::string text =
      "the measurement covers 87 % of the aperture: the points beyond 28.1 mm are missing";
  const int width = 200;
  const auto lines = WrapLabel(text, width, 0.5);
  ASSERT_GT(lines.size(), 1u);
  std::string joined;
  for (const std::string& l : lines) {
    EXPECT_LE(LabelWidth(l, 0.5), width) << l;
    joined += (joined.empty() ? "" : " ") + l;
  }
  EXPECT_EQ(joined, text);
}

TEST(WrapLabel, AWordWiderThanALineIsBrokenBetweenCharactersNotInsideOne) {
  const std::string word = "\xC2\xB5\xC2\xB5\xC2\xB5\xC2\xB5\xC2\xB5\xC2\xB5\xC2\xB5\xC2\xB5";
  const int width = LabelWidth("\xC2\xB5\xC2\xB5\xC2\xB5", 0.5);
  const auto lines = WrapLabel(word, width, 0.5);
  ASSERT_GE(lines.size(), 3u);
  std::string joined;
  for (const std::string& l : lines) {
    EXPECT_EQ(l.size() % 2, 0u) << "a two-byte sign was split";
    EXPECT_LE(LabelWidth(l, 0.5), width);
    joined += l;
  }
  EXPECT_EQ(joined, word);
}

TEST(FitLabelScale, ShrinksUntilTheTextFitsButNotBelowTheFloor) {
  const std::string text = "registration (design_from_measurement)";
  const int natural = LabelWidth(text, 0.6);
  EXPECT_DOUBLE_EQ(FitLabelScale(text, natural + 5, 0.6, 0.3), 0.6);
  const double s = FitLabelScale(text, natural / 2, 0.6, 0.1);
  EXPECT_LT(s, 0.6);
  EXPECT_LE(LabelWidth(text, s), natural / 2);
  EXPECT_DOUBLE_EQ(FitLabelScale(text, 5, 0.6, 0.4), 0.4);
}

TEST(DrawLabel, SquaredIsARaisedSmallTwo) {
  EXPECT_LT(LabelWidth("mm\xC2\xB2", 0.5), LabelWidth("mm2", 0.5));
  EXPECT_GT(LabelWidth("mm\xC2\xB2", 0.5), LabelWidth("mm", 0.5));
  EXPECT_LT(LowestInk("\xC2\xB2"), 35);  // above the baseline (40)
}

}  // namespace
}  // namespace lensqc::reports
