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
