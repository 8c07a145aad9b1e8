#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "core/errors.h"
#include "reports/colormap.h"
#include "reports/csv.h"
#include "reports/page.h"
#include "reports/png.h"
#include "test_util.h"

namespace lensqc::reports {
namespace {

TEST(Colormap, DivergingIsWhiteAtZeroAndBlueBelowRedAbove) {
  const Rgb mid = PaletteColor(Palette::kDiverging, 0.5);
  EXPECT_GT(mid.r, 240);
  EXPECT_GT(mid.g, 240);
  EXPECT_GT(mid.b, 240);
  EXPECT_GT(PaletteColor(Palette::kDiverging, 0.0).b, PaletteColor(Palette::kDiverging, 0.0).r);
  EXPECT_GT(PaletteColor(Palette::kDiverging, 1.0).r, PaletteColor(Palette::kDiverging, 1.0).b);
}

TEST(Colormap, CommonRangeClipsSymmetrisesAndWidens) {
  std::vector<double> a(1000, 1.0), b = {-2.0, 3.0};
  a[0] = 1e6;  // one wild value must not wash out the scale
  const ValueRange r = CommonRange({&a, &b}, 0.5, false, 0.0);
  EXPECT_LT(r.max, 10.0);
  const ValueRange s = CommonRange({&b}, 0.0, true, 0.0);
  EXPECT_DOUBLE_EQ(s.min, -3.0);
  EXPECT_DOUBLE_EQ(s.max, 3.0);
  const ValueRange flat = CommonRange({&a}, 1.0, false, 0.5);
  EXPECT_NEAR(flat.max - flat.min, 0.5, 1e-12);
}

TEST(Colormap, NiceTicks) {
  const auto t = NiceTicks({-1.3, 2.7}, 5);
  ASSERT_GE(t.size(), 3u);
  EXPECT_NEAR(t[1] - t[0], 1.0, 1e-12);
  EXPECT_NEAR(t.front(), -1.0, 1e-12);
}

Mesh Grid(int n, double half) {
  Mesh m;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i)
      m.vertices.emplace_back(-half + 2 * half * i / n, -half + 2 * half * j / n, 0.0);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const uint32_t a = j * (n + 1) + i;
      m.triangles.push_back({a, a + 1, a + n + 2});
      m.triangles.push_back({a, a + n + 2, a + n + 1});
    }
  return m;
}

TEST(Colormap, OneColourPerVerdictAndGreyForAnythingElse) {
  auto same = [](Rgb a, Rgb b) { return a.r == b.r && a.g == b.g && a.b == b.b; };
  const Rgb pass = VerdictRgb("pass"), fail = VerdictRgb("fail");
  const Rgb indeterminate = VerdictRgb("indeterminate"), error = VerdictRgb("error");
  EXPECT_GT(pass.g, pass.r);                              // green
  EXPECT_GT(fail.r, fail.g);                              // red
  EXPECT_GT(indeterminate.r, indeterminate.b);            // amber
  EXPECT_TRUE(error.r == error.g && error.g == error.b);  // grey
  EXPECT_TRUE(same(VerdictRgb(""), error));
  EXPECT_FALSE(same(pass, fail) || same(pass, indeterminate) || same(fail, indeterminate));
}

TEST(Page, WritesAReadablePngWithMapsHistogramAndText) {
  const Mesh mesh = Grid(20, 30.0);
  std::vector<double> values;
  for (const Vec3& v : mesh.vertices) values.push_back(v.x() * 0.1);  // a ramp in x
  Page page;
  page.title = "test page";
  page.header_lines = {"line one"};
  page.panels.push_back(MapPanel{"ramp", "D", &mesh, values, {-3, 3}, Palette::kDiverging, 0.5, {1.0}, {}});
  page.panels.push_back(HistogramPanel{"hist", "um", values, {-3, 3}, 30, Palette::kDiverging, {-1, 1}});
  page.panels.push_back(TextPanel{"figures", {{"RMS", "1.0 um"}}});
  const auto path = testing::ScratchDir() / "page.png";
  WritePagePng(page, path);
  const PngImage img = ReadPngFile(path);
  ASSERT_GT(img.height, 0);
  EXPECT_EQ(img.width, 3 * page.panel_px);
  // The ramp map: left side blue (negative), right side red (positive).
  const int side = std::min(page.panel_px - 120, page.panel_px - 60);
  const int header_h = 56 + 22;
  const uint8_t* left = img.At(10 + 12, header_h + 40 + side / 2 + 3);  // RGB
  const uint8_t* right = img.At(10 + side - 12, header_h + 40 + side / 2 + 3);
  EXPECT_GT(left[2], left[0]);    // B > R
  EXPECT_GT(right[0], right[2]);  // R > B
}

TEST(Page, MismatchedValuesAreRejected) {
  const Mesh mesh = Grid(2, 1.0);
  Page page;
  page.panels.push_back(MapPanel{"bad", "D", &mesh, {1.0}, {0, 1}, Palette::kViridis, 0, {}, {}});
  EXPECT_THROW(WritePagePng(page, testing::ScratchDir() / "x.png"), InvalidInputError);
}

TEST(Csv, WritesHeaderRowsAndEmptyForNaN) {
  const auto path = testing::ScratchDir() / "t.csv";
  WriteCsv({{"x_mm", "d_um"}, {{1.5, -0.25}, {2.0, std::nan("")}}, 10}, path);
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  EXPECT_EQ(s.str(), "x_mm,d_um\n1.5,-0.25\n2,\n");
  EXPECT_THROW(WriteCsv({{"a"}, {{1.0, 2.0}}, 10}, path), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::reports
