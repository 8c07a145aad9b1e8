// The trend charts: a rule break is drawn in the break colour and only then, the tolerance in
// its colour where there is one, and the sizes are checked. The colours are read back from the
// PNG (exact BGR values of the filled marks).
#include "reports/trend_charts.h"

#include <gtest/gtest.h>

#include <opencv2/core.hpp>

#include "core/errors.h"
#include "reports/png.h"
#include "test_util.h"

namespace lensqc::reports {
namespace {

const cv::Vec3b kBreakBgr(40, 40, 220);
const cv::Vec3b kToleranceBgr(0, 120, 230);
const cv::Vec3b kFailBgr(50, 50, 210);

size_t Pixels(const std::filesystem::path& png, const cv::Vec3b& bgr) {
  const PngImage img = ReadPngFile(png);
  EXPECT_GT(img.width, 0) << png;
  size_t n = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const uint8_t* p = img.rgb.data() + 3 * (size_t(y) * img.width + x);
      n += p[0] == bgr[2] && p[1] == bgr[1] && p[2] == bgr[0] ? 1 : 0;
    }
  return n;
}

ControlChartPlot Plot(std::vector<double> values) {
  ControlChartPlot p;
  p.title = "pv_um   all lenses";
  p.unit = "um";
  p.chart = spc::MakeIndividualsChart(values);
  p.first_label = "2026-12-14";
  p.last_label = "2026-12-15";
  return p;
}

std::vector<double> Alternating(size_t n) {
  std::vector<double> v;
  for (size_t i = 0; i < n; ++i) v.push_back(i % 2 ? 2.2 : 1.8);
  return v;
}

TEST(TrendCharts, RuleBreaksAreRedAndOnlyThen) {
  const auto dir = testing::ScratchDir();
  WriteControlChartPng(Plot(Alternating(30)), 900, 560, dir / "calm.png");
  EXPECT_EQ(Pixels(dir / "calm.png", kBreakBgr), 0u);
  std::vector<double> spike = Alternating(30);
  spike[20] = 9;  // far beyond mean + 2.66 MR-bar
  WriteControlChartPng(Plot(spike), 900, 560, dir / "spike.png");
  EXPECT_GT(Pixels(dir / "spike.png", kBreakBgr), 60u);  // at least the filled marks
}

TEST(TrendCharts, TheToleranceIsDrawnWhereThereIsOne) {
  const auto dir = testing::ScratchDir();
  ControlChartPlot p = Plot(Alternating(30));
  WriteControlChartPng(p, 900, 560, dir / "none.png");
  EXPECT_EQ(Pixels(dir / "none.png", kToleranceBgr), 0u);
  p.usl = 3;  // within the scale: a 2 px line across the chart
  WriteControlChartPng(p, 900, 560, dir / "usl.png");
  EXPECT_GT(Pixels(dir / "usl.png", kToleranceBgr), 1000u);
}

TEST(TrendCharts, YieldChartColoursTheFailures) {
  const auto dir = testing::ScratchDir();
  YieldChart c;
  c.days = {{"2026-12-14", 20, 1, 0, 0}, {"2026-12-15", 18, 0, 0, 1}};
  WriteYieldChartPng(c, 1000, 580, dir / "pass.png");
  EXPECT_EQ(Pixels(dir / "pass.png", kFailBgr), 12u * 12u);  // the legend's square alone
  c.days[1].fail = 3;
  c.reasons = {{"pv_um exceeds its limit", Verdict::kFail, 3}};
  WriteYieldChartPng(c, 1000, 580, dir / "fail.png");
  // The day's bar part and the reason bar besides the legend.
  EXPECT_GT(Pixels(dir / "fail.png", kFailBgr), 12u * 12u + 500u);
}

TEST(TrendCharts, RefusesBadSizesAndEmptyCharts) {
  const auto dir = testing::ScratchDir();
  EXPECT_THROW(WriteControlChartPng(Plot({1, 2}), 100, 560, dir / "a.png"), InvalidInputError);
  EXPECT_THROW(WriteControlChartPng(Plot({}), 900, 560, dir / "b.png"), InvalidInputError);
  EXPECT_THROW(WriteYieldChartPng(YieldChart{}, 1000, 580, dir / "c.png"), InvalidInputError);
  EXPECT_FALSE(std::filesystem::exists(dir / "a.png"));
}

}  // namespace
}  // namespace lensqc::reports
