#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <random>
#include <set>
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

TEST(Colormap, OneColourPerVerdictAndGreyForError) {
  auto same = [](Rgb a, Rgb b) { return a.r == b.r && a.g == b.g && a.b == b.b; };
  const Rgb pass = VerdictRgb(Verdict::kPass), fail = VerdictRgb(Verdict::kFail);
  const Rgb indeterminate = VerdictRgb(Verdict::kIndeterminate);
  const Rgb error = VerdictRgb(Verdict::kError);
  EXPECT_GT(pass.g, pass.r);                              // green
  EXPECT_GT(fail.r, fail.g);                              // red
  EXPECT_GT(indeterminate.r, indeterminate.b);            // amber
  EXPECT_TRUE(error.r == error.g && error.g == error.b);  // grey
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
  page.panels.push_back(
      HistogramPanel{"hist", "\xC2\xB5m", values, {-3, 3}, 30, Palette::kDiverging, {-1, 1}});
  page.panels.push_back(TextPanel{"figures", {{"RMS", "1.0 \xC2\xB5m"}}});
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

TEST(Colormap, IsoLineStepIsANiceStepGivingAtMostTenLinesAndNoneOnAFlatField) {
  EXPECT_DOUBLE_EQ(IsoLineStep(12.6, 0.0), 2.0);  // 0 to 12.6 D: 6 lines, not 50 at 0.25 D
  EXPECT_DOUBLE_EQ(IsoLineStep(10.0, 0.0), 1.0);  // exactly 10 lines
  EXPECT_DOUBLE_EQ(IsoLineStep(2.5, 0.0), 0.5);   // 0.2 would give 12
  EXPECT_DOUBLE_EQ(IsoLineStep(0.8, 0.0), 0.1);
  EXPECT_DOUBLE_EQ(IsoLineStep(10.0, 0.5), 2.0);   // at least 3 noise: 1.5 -> 2
  EXPECT_DOUBLE_EQ(IsoLineStep(0.15, 0.02), 0.0);  // a sphere: the span is the noise's
  EXPECT_DOUBLE_EQ(IsoLineStep(0.0, 0.0), 0.0);
  EXPECT_DOUBLE_EQ(IsoLineStep(std::nan(""), 0.0), 0.0);
  // A least count floors the noise: a noise-free sphere whose fitted powers differ by 0.0005 D
  // gets no lines (without it, lines every 0.00005 D), a progressive's 2 D span 0.2 D as before.
  EXPECT_DOUBLE_EQ(IsoLineStep(0.0005, 0.0), 0.00005);
  EXPECT_DOUBLE_EQ(IsoLineStep(0.0005, 0.0, 0.001), 0.0);
  EXPECT_DOUBLE_EQ(IsoLineStep(2.0, 0.0, 0.001), 0.2);
  EXPECT_DOUBLE_EQ(IsoLineStep(0.1, 0.0, 0.01), 0.05);  // at least 3 least counts: 0.03 -> 0.05
}

TEST(Page, ClippingOfCountsTheValuesBeyondTheScaleAndTheirExtremes) {
  const RangeClipping c = ClippingOf({-1.0, 0.1, 0.2, 0.44, 0.5, std::nan(""), 0.3}, {-0.3, 0.3});
  EXPECT_EQ(c.finite, 6);  // the NaN is a hole
  EXPECT_EQ(c.below, 1);
  EXPECT_EQ(c.above, 2);  // 0.3 is on the scale
  EXPECT_DOUBLE_EQ(c.lowest, -1.0);
  EXPECT_DOUBLE_EQ(c.highest, 0.5);
  const RangeClipping none = ClippingOf({std::nan("")}, {0, 1});
  EXPECT_EQ(none.finite + none.below + none.above, 0);
  EXPECT_TRUE(std::isnan(none.highest));
}

// Pixels of exactly `rgb` inside the first cell's map area of a one-map page.
int MapPixels(const Page& page, Rgb rgb) {
  const Image img = RenderPage(page);
  const int header_h = 56 + 22 * static_cast<int>(page.header_lines.size());
  const int side = std::min(page.panel_px - 120, page.panel_px - 100);
  int n = 0;
  for (int y = header_h + 41; y < header_h + 40 + side - 1; ++y)
    for (int x = 11; x < 10 + side - 1; ++x) {
      const uint8_t* p = &img.rgb[3 * (size_t(y) * img.width + x)];
      n += p[0] == rgb.r && p[1] == rgb.g && p[2] == rgb.b;
    }
  return n;
}

TEST(Page, ValuesBeyondTheColourScaleAreHatched) {
  const Mesh mesh = Grid(20, 30.0);
  std::vector<double> ramp;
  for (const Vec3& v : mesh.vertices) ramp.push_back(v.x() * 0.1);  // -3 to 3
  Page page;
  page.columns = 1;
  page.panels.push_back(
      MapPanel{"ramp", "D", &mesh, ramp, {-3.5, 3.5}, Palette::kDiverging, 0, {}, {}});
  const Rgb white{255, 255, 255};  // the hatch on RdBu's dark ends
  EXPECT_EQ(MapPixels(page, white), 0);
  std::get<MapPanel>(page.panels[0]).range = {-1.0, 1.0};
  EXPECT_GT(MapPixels(page, white), 500);  // a third of the map each side is beyond the scale
}

TEST(Page, IsoLinesAreLeftOutWhereTheFieldIsFlatToWithinItsNoise) {
  const Mesh mesh = Grid(60, 30.0);
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.02);
  std::vector<double> flat, ramp;
  for (const Vec3& v : mesh.vertices) {
    flat.push_back(5.0 + noise(rng));  // a sphere at 5.00 D, its distance zone on a level
    ramp.push_back(5.0 + 0.1 * v.x() + noise(rng));
  }
  double lo = 1e9, hi = -1e9;
  for (double v : flat) lo = std::min(lo, v), hi = std::max(hi, v);
  EXPECT_EQ(IsoLineStep(hi - lo, 0.02), 0.0);  // the step the report would choose: none
  Page page;
  page.columns = 1;
  MapPanel map{"flat", "D", &mesh, flat, {4.5, 5.5}, Palette::kViridis, 0.25, {}, {}};
  map.noise = 0.02;
  page.panels.push_back(map);
  const Rgb iso{40, 40, 40};
  EXPECT_EQ(MapPixels(page, iso), 0);  // even at a forced 0.25 D step through 5.00 D
  map.values = ramp;
  map.range = {2.0, 8.0};
  page.panels[0] = map;
  EXPECT_GT(MapPixels(page, iso), 6 * 250);  // 11 lines across a 400 px map, 5 in full
}

TEST(Page, LongTextIsWrappedInsideItsCellNeverCutAtTheEdge) {
  Page page;
  page.columns = 1;
  page.panel_px = 300;
  page.header_lines = {std::string(300, 'x')};  // wider than the page: wrapped
  page.panels.push_back(
      TextPanel{"verdict",
                {{"warning",
                  "the measurement covers 87 % of the aperture and its points beyond 28.1 mm "
                  "are missing; the verdict holds for the covered part only"}}});
  const Image img = RenderPage(page);
  EXPECT_GT(img.height, 56 + 22 * 2 + 300);  // the header took more than one line
  int ink_at_edge = 0, ink = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const uint8_t* p = &img.rgb[3 * (size_t(y) * img.width + x)];
      const bool dark = p[0] < 200 && y > 44;  // below the header band
      ink += dark;
      ink_at_edge += dark && x >= img.width - 3;
    }
  EXPECT_GT(ink, 1000);
  EXPECT_EQ(ink_at_edge, 0);
}

TEST(Page, HistogramBarsAreOutlinedSoThoseNearZeroShowOnWhite) {
  Page page;
  page.columns = 1;
  page.panels.push_back(HistogramPanel{
      "zeros", "\xC2\xB5m", std::vector<double>(100, 0.0), {-1, 1}, 20, Palette::kDiverging, {}});
  const Image img = RenderPage(page);
  int outline = 0;
  for (size_t i = 0; i + 2 < img.rgb.size(); i += 3)
    outline += img.rgb[i] == 110 && img.rgb[i + 1] == 110 && img.rgb[i + 2] == 110;
  EXPECT_GT(outline, 2 * (page.panel_px - 130) - 20);  // both sides of the full-height bar
}

// Issue 33.6: a map with a clip outline is drawn to it exactly, not to the staircase of its mesh's
// cells: on a 4 mm grid whose nodes beyond r = 12 mm have no value, a 12 mm circle with the fill
// of a cell gives a disc of coloured pixels, round to a pixel and a half.
TEST(Page, AClipOutlineDrawsTheMapToItsEdgeExactly) {
  const Mesh mesh = Grid(8, 16.0);  // 4 mm cells over [-16, 16] mm
  std::vector<double> values;
  for (const Vec3& v : mesh.vertices) values.push_back(v.head<2>().norm() <= 12.0 ? 1.0 : NAN);
  MapPanel map{"disc", "D", &mesh, values, {0, 2}, Palette::kViridis, 0.0, {}, {}};
  for (int k = 0; k < 360; ++k)
    map.clip_mm.emplace_back(12 * std::cos(k * M_PI / 180), 12 * std::sin(k * M_PI / 180));
  map.clip_fill_mm = 6;
  Page page;
  page.title = "clip";
  page.columns = 1;
  page.panels.push_back(map);
  const Image img = RenderPage(page);
  const Rgb mid = PaletteColor(Palette::kViridis, 0.5);
  std::vector<std::pair<int, int>> coloured;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < 10 + page.panel_px - 120; ++x) {  // the map's area, not its colour bar
      const uint8_t* p = &img.rgb[3 * (static_cast<size_t>(y) * img.width + x)];
      if (p[0] == mid.r && p[1] == mid.g && p[2] == mid.b) coloured.emplace_back(x, y);
    }
  ASSERT_GT(coloured.size(), 1000u);
  double cx = 0, cy = 0;
  for (const auto& [x, y] : coloured) cx += x, cy += y;
  cx /= coloured.size(), cy /= coloured.size();
  const double radius = std::sqrt(coloured.size() / M_PI);
  // Every coloured pixel within the disc of that area, and every pixel well inside it coloured.
  size_t inside_disc = 0;
  for (const auto& [x, y] : coloured) {
    EXPECT_LE(std::hypot(x - cx, y - cy), radius + 1.5);
    inside_disc += std::hypot(x - cx, y - cy) <= radius - 1.5;
  }
  size_t should = 0;
  for (int y = static_cast<int>(cy - radius); y <= cy + radius; ++y)
    for (int x = static_cast<int>(cx - radius); x <= cx + radius; ++x)
      should += std::hypot(x - cx, y - cy) <= radius - 1.5;
  EXPECT_GE(inside_disc + 40, should);  // the optical axis cross-hair (25 px) aside
}

// Issue 33.6: mm axes along a map's edges, their labels in the page's text.
TEST(Page, MmAxesLabelTheMapInMillimetres) {
  const Mesh mesh = Grid(10, 20.0);
  std::vector<double> values(mesh.NumVertices(), 1.0);
  MapPanel map{"axes", "D", &mesh, values, {0, 2}, Palette::kViridis, 0.0, {}, {}};
  map.mm_axes = true;
  Page page;
  page.columns = 1;
  page.panels.push_back(map);
  const Image img = RenderPage(page);
  std::set<std::string> text;
  for (const TextRun& run : img.text) text.insert(run.text);
  for (const char* label : {"mm", "-20", "-10", "0", "10", "20"}) EXPECT_TRUE(text.count(label)) << label;
  map.mm_axes = false;
  page.panels = {map};
  std::set<std::string> none;
  for (const TextRun& run : RenderPage(page).text) none.insert(run.text);
  EXPECT_FALSE(none.count("-10"));
}

// Issue 33.5: a wide picture (the reference-point table) spans the cells it asks for, and panels
// after it start the next row.
TEST(Page, AWideImagePanelSpansItsColumns) {
  Page page;
  page.columns = 3;
  page.panels.push_back(TextPanel{"a", {}});
  page.panels.push_back(TextPanel{"b", {}});
  page.panels.push_back(ImagePanel{"wide", 10, 10, std::vector<uint8_t>(300, 0), {}, 3});
  page.panels.push_back(TextPanel{"c", {}});
  const std::vector<PanelPlace> at = PanelPlaces(page);
  ASSERT_EQ(at.size(), 4u);
  EXPECT_EQ(at[1].column, 1);
  EXPECT_EQ(at[2].row, 1);
  EXPECT_EQ(at[2].column, 0);
  EXPECT_EQ(at[2].span, 3);
  EXPECT_EQ(at[3].row, 2);
  // The picture's row is as high as the picture drawn (10 px under its title), no more.
  EXPECT_EQ(at[2].y, page.panel_px);
  EXPECT_EQ(at[2].height, 36 + 10 + 8);
  EXPECT_EQ(at[3].y, page.panel_px + 54);
  EXPECT_EQ(RenderPage(page).height, 56 + 2 * page.panel_px + 54 + 10);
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

// Rows are formatted in parallel blocks of 8 192, sixteen blocks a batch: a table of more than a
// batch comes out as one thread would write it.
TEST(Csv, ALargeTableIsWrittenInOrder) {
  CsvTable t{{"i", "v"}, {}, 10};
  std::string expected = "i,v\n";
  for (int i = 0; i < 140000; ++i) {
    const double v = i % 7 == 0 ? std::nan("") : 0.001 * i - 3.5;
    t.rows.push_back({double(i), v});
    expected += std::to_string(i) + "," + CsvNumber(v, 10) + "\n";
  }
  const auto path = testing::ScratchDir() / "large.csv";
  WriteCsv(t, path);
  std::ifstream in(path);
  std::stringstream s;
  s << in.rdbuf();
  EXPECT_EQ(s.str(), expected);
}

TEST(Csv, NumbersAreWhatPrintfsGeneralFormatWrites) {
  std::vector<double> values = {0.0, -0.0, 1.0, -1.5, 0.1, 1.0 / 3, 123456789012.0, 1e21, 1e-300,
                                5e-324, 1.7976931348623157e308, 99999.99999, 0.000123456789, 2.5e-5};
  uint64_t bits = 0x9e3779b97f4a7c15ull;
  for (int i = 0; i < 2000; ++i) {  // random doubles of every exponent
    bits = bits * 6364136223846793005ull + 1442695040888963407ull;
    double v;
    std::memcpy(&v, &bits, sizeof v);
    if (std::isfinite(v)) values.push_back(v);
  }
  for (int digits : {1, 6, 10, 15, 17})
    for (double v : values) {
      char expected[64];
      std::snprintf(expected, sizeof expected, "%.*g", digits, v);
      ASSERT_EQ(CsvNumber(v, digits), expected) << digits << " digits";
    }
  EXPECT_EQ(CsvNumber(std::nan(""), 10), "");
  EXPECT_EQ(CsvNumber(-INFINITY, 10), "");
}

}  // namespace
}  // namespace lensqc::reports
