// The placement panel drawn into a region of a larger page, and its refusals.
#include "reports/placement_panel.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "core/errors.h"
#include "reports/png.h"
#include "test_util.h"

namespace lensqc::reports {
namespace {

PlacementPanelData Sample() {
  PlacementPanelData d;
  d.rows = {{"axis error", "+4.02 +- 0.01 deg", "3.0 deg", Verdict::kFail, true},
            {"prism", "+0.250 +- 0.001 pdpt", "0.33 pdpt", Verdict::kPass, true}};
  d.notes = {"decentration_mm not judged: the data cannot determine the decentration along x"};
  d.draw_axis = true;
  d.design_axis_deg = 30;
  d.axis_error_deg = 4;
  d.draw_decentration = true;
  d.decentration_mm = Vec2(0.3, -0.2);
  d.decentration_limit_mm = 1.0;
  d.draw_prism = true;
  d.prism_dpt = 0.25;
  d.prism_base_deg = 120;
  return d;
}

TEST(PlacementPanel, DrawsOnlyInsideItsRegion) {
  cv::Mat page(700, 900, CV_8UC3, cv::Scalar(10, 20, 30));
  DrawPlacementPanel(page, PixelRegion{300, 100, 500, 560}, Sample());
  // Outside the region the page is untouched; inside it is drawn (white background, ink).
  EXPECT_EQ(page.at<cv::Vec3b>(50, 50), cv::Vec3b(10, 20, 30));
  EXPECT_EQ(page.at<cv::Vec3b>(699, 899), cv::Vec3b(10, 20, 30));
  EXPECT_EQ(page.at<cv::Vec3b>(102, 302), cv::Vec3b(255, 255, 255));
  const cv::Mat inside = page(cv::Rect(300, 100, 500, 560));
  EXPECT_GT(cv::countNonZero(inside.clone().reshape(1) < 200), 1000);
  const auto png = testing::ScratchDir() / "page.png";
  WritePngFile(PixelRows{page.data, page.cols, page.rows, page.step, ChannelOrder::kBgr}, png);
  EXPECT_EQ(ReadPngFile(png).width, 900);
}

TEST(PlacementPanel, RefusesARegionOutsideThePageOrTooSmall) {
  cv::Mat page(400, 400, CV_8UC3);
  EXPECT_THROW(DrawPlacementPanel(page, PixelRegion{300, 0, 300, 300}, Sample()),
               InvalidInputError);
  EXPECT_THROW(DrawPlacementPanel(page, PixelRegion{0, 0, 150, 300}, Sample()),
               InvalidInputError);
  cv::Mat grey(400, 400, CV_8UC1);
  EXPECT_THROW(DrawPlacementPanel(grey, PixelRegion{0, 0, 300, 300}, Sample()),
               InvalidInputError);
  EXPECT_THROW(WritePlacementPanelPng(Sample(), 100, 100, testing::ScratchDir() / "x.png"),
               InvalidInputError);
}

}  // namespace
}  // namespace lensqc::reports
