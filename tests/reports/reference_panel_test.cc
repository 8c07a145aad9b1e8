// The reference-point report pieces render, put marks where the mapping says and write PNGs
// (under the test's scratch folder, kept for a person to look at with LENSQC_TEST_KEEP=1).
#include "reports/reference_panel.h"
#include "reports/page.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc::reports {
namespace {

std::filesystem::path OutDir() {
  return lensqc::testing::ScratchDir();
}

const uint8_t* Pixel(const Image& img, int x, int y) {
  return &img.rgb[(static_cast<size_t>(y) * img.width + x) * 3];
}

TEST(ReferencePanel, MarksLandWhereTheMappingPutsThem) {
  Image img;
  img.width = img.height = 400;
  img.rgb.assign(400 * 400 * 3, 0);
  for (size_t i = 0; i < img.rgb.size(); i += 3) img.rgb[i] = 200, img.rgb[i + 1] = 120;  // a map
  MapFrame frame;
  frame.px_per_mm = 5;
  frame.centre_mm = Vec2(0, 0);
  frame.centre_px = Vec2(200, 200);
  const Vec2 drp = frame.ToPixel(Vec2(0, 8));
  EXPECT_EQ(drp, Vec2(200, 160));  // y up
  MarkReferencePoints(View(img), frame,
                      {{"DRP", Vec2(0, 8), 2.5, 5.0},
                       {"NRP", Vec2(-2, -14), 2.5, 5.0},
                       {"FC", Vec2(0, 4), 0, 0},
                       {"far", Vec2(100, 100), 2.5, 5}});
  // The cross's centre is ink (black).
  const uint8_t* c = Pixel(img, 200, 160);
  EXPECT_LT(c[0] + c[1] + c[2], 60);
  // The fit circle's rim (2.5 mm = 12.5 px) is ink or halo, the map between untouched.
  const uint8_t* rim = Pixel(img, 200, 160 + 13);
  EXPECT_TRUE(rim[0] < 40 || rim[0] > 240) << int(rim[0]);
  const uint8_t* inside = Pixel(img, 200 + 5, 160 + 5);
  EXPECT_EQ(inside[0], 200);
  WritePng(img, OutDir() / "marks.png");
}

TEST(ReferencePanel, TableRendersEveryRowWithVerdictColours) {
  ReferenceTable t;
  t.title = "Power at the reference points";
  ReferenceTableRow drp;
  drp.name = "DRP";
  drp.xy_mm = Vec2(0, 8);
  drp.design_mean_sphere_dpt = 5.02;
  drp.measured_mean_sphere_dpt = 5.03;
  drp.mean_sphere_error_dpt = {0.012, 0.16, 0.006, Verdict::kPass};
  drp.design_cylinder_dpt = 0.01;
  drp.measured_cylinder_dpt = 0.02;
  drp.cylinder_error_dpt = {0.015, 0.16, 0.01, Verdict::kPass};
  drp.count = 79;
  ReferenceTableRow nrp = drp;
  nrp.name = "NRP";
  nrp.xy_mm = Vec2(0, -14);
  nrp.design_mean_sphere_dpt = 6.92;
  nrp.measured_mean_sphere_dpt = 7.07;
  nrp.mean_sphere_error_dpt = {0.15, std::nan(""), 0.006, std::nullopt};
  nrp.cylinder_error_dpt = {0.02, std::nan(""), 0.01, std::nullopt};
  ReferenceTableRow prp = drp;
  prp.name = "PRP";
  prp.axis_deg = 93.9;
  prp.axis_error_deg = {3.9, 3.0, 0.2, Verdict::kFail};
  prp.cylinder_error_dpt = {0.18, 0.13, 0.01, Verdict::kFail};
  prp.mean_sphere_error_dpt = {0.15, 0.16, 0.02, Verdict::kIndeterminate};
  t.rows = {drp, nrp, prp};
  t.extra = {{"Addition error (NRP - DRP)", {0.146, 0.12, 0.009, Verdict::kFail}},
             {"DRP zone max |dS|", {0.53, 0.16, 0.01, Verdict::kFail}}};
  t.notes = {"Standard ansi-z80.1-2015 (progressive)", "second note"};
  const Image img = RenderReferenceTable(t, 1040);
  EXPECT_EQ(img.width, 1040);
  EXPECT_GT(img.height, 36 + 24 * 4 + 24 * 2);
  // Some red (a failing figure) appears.
  bool red = false;
  for (size_t i = 0; i < img.rgb.size(); i += 3)
    red = red || (img.rgb[i] > 180 && img.rgb[i + 1] < 80 && img.rgb[i + 2] < 80);
  EXPECT_TRUE(red);
  WritePng(img, OutDir() / "table.png");
  EXPECT_THROW(RenderReferenceTable(t, 100), InvalidInputError);
  // Issue 33.5: the table's text is at least the page's body text (a text panel's rows), and a
  // page draws it across its three cells unscaled.
  Page page;
  page.panels.push_back(TextPanel{"figures", {{"RMS", "0.958 um"}}});
  const Image wide = RenderReferenceTable(t, 3 * page.panel_px - 8);
  page.panels.push_back(ImagePanel{"reference points", wide.width, wide.height, wide.rgb, wide.text, 3});
  const Image rendered = RenderPage(page);
  float body = 0;
  for (const TextRun& run : rendered.text)
    if (run.text == "0.958 um") body = run.size;
  ASSERT_GT(body, 0);
  size_t table_runs = 0;
  for (const TextRun& run : rendered.text)
    if (run.y > 56 + page.panel_px) {  // the second row: the table
      ++table_runs;
      EXPECT_GE(run.size, body - 1e-3f) << run.text;
    }
  EXPECT_GT(table_runs, 30u);
}

// Issue 33.6: a point whose cylinder is below the axis criterion's lower bound (0.01 D, an axis
// of 101.7 that is noise) shows "—" in the axis column, one above it its axis.
TEST(ReferencePanel, NoAxisIsShownWhereTheCylinderHasNone) {
  ReferenceTable t;
  t.title = "Power at the reference points";
  ReferenceTableRow drp;
  drp.name = "DRP";
  drp.measured_cylinder_dpt = 0.01;
  drp.axis_deg = 101.7;
  drp.no_axis = true;
  ReferenceTableRow prp = drp;
  prp.name = "PRP";
  prp.measured_cylinder_dpt = 1.0;
  prp.axis_deg = 93.9;
  prp.no_axis = false;
  t.rows = {drp, prp};
  const Image img = RenderReferenceTable(t, 1040);
  size_t dashes = 0;
  bool axis = false;
  for (const TextRun& run : img.text) {
    EXPECT_NE(run.text, "101.7");
    dashes += run.text == "\u2014";
    axis = axis || run.text == "93.9";
  }
  EXPECT_EQ(dashes, 1u);
  EXPECT_TRUE(axis);
}

TEST(ReferencePanel, CorridorProfileDrawsDesignAndMeasured) {
  CorridorProfile p;
  p.drp_y_mm = 8;
  p.fc_y_mm = 4;
  p.nrp_y_mm = -14;
  p.design_addition_dpt = 1.9;
  p.measured_addition_dpt = 2.05;
  for (double y = -20; y <= 15; y += 0.5) {
    const double t = std::clamp((4 - y) / 18, 0.0, 1.0);
    const double add = 2 * (6 * std::pow(t, 5) - 15 * std::pow(t, 4) + 10 * std::pow(t, 3));
    CorridorSample s;
    s.y_mm = y;
    s.design_mean_sphere_dpt = 5 + add;
    s.measured_mean_sphere_dpt = 5 + add + (y < -8 ? 0.15 : 0.0);
    s.design_cylinder_dpt = 0.05 * add;
    s.measured_cylinder_dpt = 0.05 * add + 0.02;
    p.samples.push_back(s);
  }
  const Image img = RenderCorridorProfile(p, 900, 480);
  EXPECT_EQ(img.width, 900);
  EXPECT_EQ(img.height, 480);
  WritePng(img, OutDir() / "corridor.png");
  p.samples.resize(1);
  EXPECT_THROW(RenderCorridorProfile(p), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::reports
