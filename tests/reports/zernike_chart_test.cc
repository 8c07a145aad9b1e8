// The Zernike bar chart: drawn into a region of a page and alone as PNG (looked at by hand when
// it was written: LENSQC_KEEP_CHART=path keeps a copy).
#include "reports/zernike_chart.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <opencv2/core.hpp>

#include "core/errors.h"
#include "reports/png.h"
#include "test_util.h"

namespace lensqc::reports {
namespace {

ZernikeFit SomeFit() {
  ZernikeFit fit;
  fit.order = 8;
  fit.radius_mm = 30;
  fit.coefficients.assign(45, 0.0);
  fit.coefficients[3] = -0.42;
  fit.coefficients[4] = 1.25;
  fit.coefficients[5] = 0.8;
  fit.coefficients[7] = -0.15;
  fit.coefficients[12] = 0.3;
  fit.coefficients[24] = -0.05;
  return fit;
}

TEST(ZernikeChart, LabelsTheNamedTerms) {
  const ZernikeChart c = MakeZernikeChart(SomeFit());
  ASSERT_EQ(c.bars.size(), 17u);
  EXPECT_EQ(c.bars[4].label, "j4  defocus");
  EXPECT_EQ(c.bars[5].label, "j5  astigmatism 0/90 deg (vertical)");
  EXPECT_EQ(c.bars[15].label, "j24  secondary spherical");
  EXPECT_DOUBLE_EQ(c.bars[4].value_um, 1.25);
}

TEST(ZernikeChart, TickLabelsStaySymmetricAboutZeroOnANarrowAxis) {
  // Five ticks -0.1 .. 0.1, 20 px apart, in a 140 px region. A left-to-right pass kept -0.100
  // and 0.050 where every label did not fit.
  const std::vector<int> centres = {30, 50, 70, 90, 110};
  const std::vector<size_t> all = {0, 1, 2, 3, 4}, every_second = {0, 2, 4}, ends = {0, 4};
  EXPECT_EQ(TickLabelsShown(centres, std::vector<int>(5, 14), 2, 140, 6), all);
  EXPECT_EQ(TickLabelsShown(centres, std::vector<int>(5, 30), 2, 140, 6), every_second);
  // 46 px labels overprint every second one: the ends, the axis's extent.
  EXPECT_EQ(TickLabelsShown(centres, std::vector<int>(5, 46), 2, 140, 6), ends);
  // In a 120 px region 0.1's label runs over the edge: zero's alone, not a lopsided pair.
  EXPECT_EQ(TickLabelsShown(centres, std::vector<int>(5, 30), 2, 120, 6),
            (std::vector<size_t>{2}));
  EXPECT_TRUE(TickLabelsShown(centres, std::vector<int>(5, 200), 2, 140, 6).empty());
}

TEST(ZernikeChart, DrawsInsideTheRegionOnlyAndWritesPng) {
  const ZernikeChart chart = MakeZernikeChart(SomeFit());
  cv::Mat page(700, 900, CV_8UC3, cv::Scalar(10, 20, 30));
  DrawZernikeChart(chart, page, 100, 50, 640, 520);
  EXPECT_EQ(page.at<cv::Vec3b>(10, 10), cv::Vec3b(10, 20, 30));  // outside: untouched
  EXPECT_EQ(page.at<cv::Vec3b>(600, 800), cv::Vec3b(10, 20, 30));
  // Some red (positive defocus) and some blue (negative oblique astigmatism) pixels inside.
  int red = 0, blue = 0;
  for (int y = 50; y < 570; ++y)
    for (int x = 100; x < 740; ++x) {
      const cv::Vec3b p = page.at<cv::Vec3b>(y, x);
      red += p[2] > 150 && p[0] < 120;
      blue += p[0] > 150 && p[2] < 120;
    }
  EXPECT_GT(red, 500);
  EXPECT_GT(blue, 100);
  EXPECT_THROW(DrawZernikeChart(chart, page, 400, 400, 640, 520), InvalidInputError);

  const auto png = testing::ScratchDir() / "zernike.png";
  WriteZernikeChartPng(chart, 640, 520, png);
  const PngImage back = ReadPngFile(png);
  EXPECT_EQ(back.width, 640);
  EXPECT_EQ(back.height, 520);
  if (const char* keep = std::getenv("LENSQC_KEEP_CHART"))
    WriteZernikeChartPng(chart, 640, 520, keep);
  EXPECT_THROW(WriteZernikeChartPng(chart, 50, 50, png), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::reports
