// lensqc trend's computations on history rows with known values: the selection (latest check of a
// lens, dates), the groups ("(none)" for an empty station), what counts in capability and what
// only in the yield, the tolerance taken from the rows' options, the failure reasons, and the
// files RunTrend writes from a real history database.
#include "qc/plant/trend.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "core/errors.h"
#include "core/log.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

HistoryRecord Row(const std::string& lens,
                  const std::string& day,
                  Verdict verdict,
                  double pv_um,
                  const std::string& station = "",
                  double pv_tolerance_um = 16) {
  HistoryRecord r;
  r.key = {lens, "design-hash", "measured-hash-" + lens, "options-hash"};
  r.started_utc = r.finished_utc = day + "T10:00:00Z";
  r.design_path = "/lab/designs/d1/design.step";
  r.measured_path = "/lab/in/" + lens + ".xyz";
  r.options_json = std::isfinite(pv_tolerance_um)
                       ? Str("{\"pv_um\":", pv_tolerance_um, ",\"rms_um\":2}")
                       : std::string("{\"pv_um\":null,\"rms_um\":2}");
  r.station = station;
  r.verdict = verdict;
  r.reason = verdict == Verdict::kPass ? "all criteria met outside their guard bands"
                                       : "pv_um 12.3 exceeds its limit 10 (U 0.8)";
  if (verdict != Verdict::kError) {
    r.figures.Set("pv_um", pv_um);
    r.figures.Set("rms_um", pv_um / 5);
    r.figures_json = Str("{\"zernike_rms_um\":", pv_um / 10, ",\"placement_prism_dpt\":null}");
  } else {
    r.reason = "/lab/in/" + lens + ".xyz:1: field 1 ('x') is not a number";
  }
  return r;
}

TrendOptions Options(TrendGrouping by = TrendGrouping::kStation) {
  TrendOptions o;
  o.db = "/lab/history.sqlite";
  o.out_dir = "/lab/trend";
  o.by = by;
  return o;
}

const TrendSeries* Find(const TrendGroup& g, const std::string& criterion) {
  for (const TrendSeries& s : g.series)
    if (s.criterion == criterion) return &s;
  return nullptr;
}

// Thirty lenses alternating PV 9 and 11 um with tolerance 16 um (upper only): Cpk = 1.128
// (see the SPC unit's known answers); Cp and Pp do not apply.
TEST(Trend, CapabilityFromTheChecksWithAnUpperTolerance) {
  std::vector<HistoryRecord> rows;
  for (int i = 0; i < 30; ++i)
    rows.push_back(Row(Str("L", i), "2026-12-14", Verdict::kPass, i % 2 ? 11 : 9, "st1"));
  rows.push_back(Row("E1", "2026-12-14", Verdict::kError, kUnset, "st1"));
  const TrendResult r = ComputeTrend(rows, Options());
  ASSERT_EQ(r.groups.size(), 2u);  // all, st1
  EXPECT_EQ(r.groups[0].name, "all");
  EXPECT_EQ(r.groups[0].lenses, 31u);
  EXPECT_EQ(r.groups[0].error, 1u);
  const TrendSeries* pv = Find(r.groups[1], "pv_um");
  ASSERT_NE(pv, nullptr);
  EXPECT_EQ(pv->values.size(), 30u);  // the error row counts in the yield only
  EXPECT_DOUBLE_EQ(pv->spec.usl, 16);
  EXPECT_TRUE(std::isnan(pv->spec.lsl));
  EXPECT_NEAR(pv->capability.cpk, 1.128, 1e-12);
  EXPECT_NEAR(pv->capability.ppk, 1.96638416050035, 1e-12);
  EXPECT_TRUE(std::isnan(pv->capability.cp));
  EXPECT_TRUE(std::isnan(pv->capability.pp));
  // A figure of figures_json: a series of its own, without a tolerance; a null figure none.
  const TrendSeries* zernike = Find(r.groups[1], "zernike_rms_um");
  ASSERT_NE(zernike, nullptr);
  EXPECT_FALSE(zernike->spec.Any());
  EXPECT_TRUE(std::isnan(zernike->capability.cpk));
  EXPECT_EQ(Find(r.groups[1], "placement_prism_dpt"), nullptr);
  ASSERT_EQ(r.days.size(), 1u);
  EXPECT_EQ(r.days[0].pass, 30u);
  EXPECT_EQ(r.days[0].error, 1u);
}

TEST(Trend, GroupsEmptyValuesAsNoneAndCountsEachLensOnceByItsLatestCheck) {
  std::vector<HistoryRecord> rows = {
      Row("A", "2026-12-13", Verdict::kFail, 12, "st1"),
      Row("B", "2026-12-13", Verdict::kPass, 3, ""),
      Row("A", "2026-12-14", Verdict::kPass, 4, "st1"),  // A again, same files: this one counts
      Row("C", "2026-12-15", Verdict::kIndeterminate, 9.9, "st2"),
  };
  const TrendResult r = ComputeTrend(rows, Options());
  EXPECT_EQ(r.rows_read, 4u);
  EXPECT_EQ(r.rows_superseded, 1u);
  EXPECT_EQ(r.lenses, 3u);
  ASSERT_EQ(r.groups.size(), 4u);
  EXPECT_EQ(r.groups[1].name, "(none)");
  EXPECT_EQ(r.groups[2].name, "st1");
  EXPECT_EQ(r.groups[2].pass, 1u);
  EXPECT_EQ(r.groups[2].fail, 0u);
  EXPECT_EQ(Find(r.groups[2], "pv_um")->values, std::vector<double>{4});
  EXPECT_EQ(r.groups[3].slug, "g03-st2");
  // Days in date order; the latest check of A lies on the 14th.
  ASSERT_EQ(r.days.size(), 3u);
  EXPECT_EQ(r.days[0].day, "2026-12-13");
  EXPECT_EQ(r.days[0].pass, 1u);
  EXPECT_EQ(r.days[0].fail, 0u);
  EXPECT_EQ(r.days[2].indeterminate, 1u);
  // Fewer than 25 lenses: no capability.
  EXPECT_FALSE(Find(r.groups[0], "pv_um")->capability.enough);
  EXPECT_TRUE(std::isnan(Find(r.groups[0], "pv_um")->capability.cpk));
}

// Issue 32: the yield after the dispositions: a lens's latest check decided by its latest
// disposition (accept a pass, reject or recheck none); a disposition of a superseded check of the
// same files, or none, leaves the verdict as it was.
TEST(Trend, TheYieldAfterDispositionTakesEachSelectedCheckSLatestDecision) {
  std::vector<HistoryRecord> rows = {
      Row("A", "2026-12-14", Verdict::kFail, 12), Row("B", "2026-12-14", Verdict::kPass, 3),
      Row("C", "2026-12-14", Verdict::kIndeterminate, 9), Row("D", "2026-12-14", Verdict::kFail, 20),
      Row("E", "2026-12-14", Verdict::kFail, 12), Row("E", "2026-12-14", Verdict::kPass, 4)};
  for (size_t i = 0; i < rows.size(); ++i) rows[i].row_id = static_cast<long long>(i + 1);
  auto decide = [](long long check, Decision d) {
    Disposition x;
    x.check_id = check;
    x.decision = d;
    return x;
  };
  const std::vector<Disposition> dispositions = {
      decide(1, Decision::kRecheck), decide(1, Decision::kAccept),  // A: accepted at last
      decide(2, Decision::kReject),                                  // B: a pass rejected
      decide(3, Decision::kAccept),                                  // C: accepted
      decide(5, Decision::kReject)};  // E's superseded check: E counts as its latest, a pass
  const TrendResult r = ComputeTrend(rows, Options(), dispositions);
  EXPECT_EQ(r.lenses, 5u);
  EXPECT_EQ(r.pass, 2u);                    // B, E as checked
  EXPECT_EQ(r.pass_after_disposition, 3u);  // A, C, E
  EXPECT_EQ(r.dispositions_applied, 3u);
  ASSERT_EQ(r.days.size(), 1u);
  EXPECT_EQ(r.days[0].pass, 2u);  // the verdicts as recorded
  EXPECT_EQ(r.days[0].fail, 2u);
  EXPECT_EQ(r.days[0].pass_after_disposition, 3u);
  EXPECT_EQ(ComputeTrend(rows, Options()).pass_after_disposition, 2u);  // none: as checked
}

TEST(Trend, ADesignIsItsContentNamedByItsPath) {
  auto row = [](const std::string& lens, const std::string& path, const std::string& hash) {
    HistoryRecord r = Row(lens, "2026-12-14", Verdict::kPass, 2);
    r.design_path = path;
    r.key.design_sha256 = hash;
    return r;
  };
  const std::vector<HistoryRecord> rows = {
      row("A", "/st1/designs/sv/design.step", "aaaa1111"),
      row("B", "/st2/copy/sv/design.step", "aaaa1111"),  // the same file elsewhere
      row("C", "/st1/designs/pal/design.step", "bbbb2222"),
      row("D", "/st1/designs/pal/design.step", "cccc3333"),  // revised under the same name
  };
  const TrendResult r = ComputeTrend(rows, Options(TrendGrouping::kDesign));
  ASSERT_EQ(r.groups.size(), 4u);
  // Named by the path of the design's latest check without the shared folder "/".
  EXPECT_EQ(r.groups[1].name, "st1/designs/pal/design.step (bbbb2222)");
  EXPECT_EQ(r.groups[2].name, "st1/designs/pal/design.step (cccc3333)");
  EXPECT_EQ(r.groups[3].name, "st2/copy/sv/design.step");
  EXPECT_EQ(r.groups[3].lenses, 2u);
}

// Issue 33.3: six files of one surface written a second apart differ in their header's timestamp,
// so in their bytes; grouped by the geometry hash they are one design. A row from before the
// geometry hash is known by its file's hash.
TEST(Trend, ADesignIsItsGeometryWhateverItsFileHeaderSays) {
  std::vector<HistoryRecord> rows;
  for (int i = 0; i < 6; ++i) {
    HistoryRecord r = Row(Str("L", i), "2026-12-14", Verdict::kPass, 2);
    r.design_path = Str("/lab/export/design-", i, ".step");
    r.key.design_sha256 = Str("file", i);
    r.design_geometry_sha256 = "geometry1";
    rows.push_back(r);
  }
  HistoryRecord old = Row("L6", "2026-12-13", Verdict::kPass, 2);
  old.key.design_sha256 = "file6";
  rows.push_back(old);
  const TrendResult r = ComputeTrend(rows, Options(TrendGrouping::kDesign));
  ASSERT_EQ(r.groups.size(), 3u);  // all, the geometry, the old row's file
  size_t six = 0;
  for (const TrendGroup& g : r.groups) six += g.name != "all" && g.lenses == 6;
  EXPECT_EQ(six, 1u);
  // Below the least count for indices, capability still gives n, mean and s.
  const TrendSeries* pv = Find(r.groups[0], "pv_um");
  ASSERT_NE(pv, nullptr);
  EXPECT_EQ(pv->capability.n, 7u);
  EXPECT_FALSE(pv->capability.enough);
  EXPECT_NEAR(pv->capability.mean, 2.0, 1e-12);
}

TEST(Trend, SelectsTheDatesInclusiveAndRefusesAnEmptySelection) {
  std::vector<HistoryRecord> rows;
  for (const char* day : {"2026-12-10", "2026-12-11", "2026-12-12", "2026-12-13"})
    rows.push_back(Row(Str("L", day), day, Verdict::kPass, 2, "", 16));
  TrendOptions o = Options(TrendGrouping::kDay);
  o.since = "2026-12-11";
  o.until = "2026-12-12";
  const TrendResult r = ComputeTrend(rows, o);
  EXPECT_EQ(r.lenses, 2u);
  ASSERT_EQ(r.groups.size(), 3u);
  EXPECT_EQ(r.groups[1].name, "2026-12-11");
  EXPECT_EQ(r.groups[2].name, "2026-12-12");
  o.since = "2026-12-14";
  o.until = "";
  EXPECT_THROW(ComputeTrend(rows, o), InvalidInputError);
  EXPECT_THROW(ComputeTrend({}, Options()), InvalidInputError);
}

TEST(Trend, TolerancesThatDifferGiveNoIndices) {
  std::vector<HistoryRecord> rows;
  for (int i = 0; i < 30; ++i)
    rows.push_back(Row(Str("L", i), "2026-12-14", Verdict::kPass, 5 + i % 3, "", i < 15 ? 10 : 12));
  const TrendResult r = ComputeTrend(rows, Options());
  const TrendSeries* pv = Find(r.groups[0], "pv_um");
  EXPECT_TRUE(pv->tolerances_differ);
  EXPECT_FALSE(pv->spec.Any());
  EXPECT_TRUE(std::isnan(pv->capability.cpk));
  EXPECT_TRUE(pv->capability.enough);
  // rms_um's tolerance is the same in every row.
  EXPECT_DOUBLE_EQ(Find(r.groups[0], "rms_um")->spec.usl, 2);
}

TEST(Trend, ReasonsLoseTheirNumbersPathsAndDetails) {
  HistoryRecord r = Row("A", "2026-12-14", Verdict::kFail, 12);
  r.reason =
      "pv_um 12.3 exceeds its limit 10 (U 0.8); rms_um 2.1 is within U of its limit 2 (U 0.3)";
  EXPECT_EQ(ReasonCategories(r), (std::vector<std::string>{"pv_um exceeds its limit",
                                                           "rms_um is within U of its limit"}));
  r.verdict = Verdict::kIndeterminate;
  r.reason =
      "the measured points cover 71% of the 30 mm clear aperture (from the design; a "
      "verdict needs 80%); zernike_j4 not judged: too few points";
  EXPECT_EQ(ReasonCategories(r),
            (std::vector<std::string>{"the measured points cover of the mm clear aperture",
                                      "zernike_j4 not judged: too few points"}));
  r.verdict = Verdict::kError;
  r.reason = "/lab/in/L7.xyz:1: field 1 ('x') is not a number";
  EXPECT_EQ(ReasonCategories(r), std::vector<std::string>{"FILE: field is not a number"});
  r.verdict = Verdict::kPass;
  EXPECT_TRUE(ReasonCategories(r).empty());
}

TEST(Trend, OptionsAreValidatedWithTheOptionNamed) {
  EXPECT_EQ(ParseTrendGrouping("generator", "--by"), TrendGrouping::kGenerator);
  try {
    ParseTrendGrouping("shift", "--by");
    FAIL() << "no error";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("--by: 'shift'"), std::string::npos) << e.what();
  }
  TrendOptions o = Options();
  o.since = "2028-02-29";  // a leap day
  EXPECT_NO_THROW(o.Validate());
  o.since = "2026-02-29";
  EXPECT_THROW(o.Validate(), InvalidInputError);
  o.since = "2026-12-15";
  o.until = "2026-12-14";
  EXPECT_THROW(o.Validate(), InvalidInputError);
}

// Through a real database: History::Record, then RunTrend writes every file it promises.
TEST(Trend, RunTrendWritesChartsCapabilityYieldAndThePage) {
  const std::filesystem::path dir = testing::ScratchDir();
  {
    History history(dir / "history.sqlite");
    for (int i = 0; i < 26; ++i)
      history.Record(Row(Str("L", i), i < 13 ? "2026-12-14" : "2026-12-15",
                         i == 5 ? Verdict::kFail : Verdict::kPass, 3 + (i * 7) % 5 * 0.5));
  }
  TrendOptions o;
  o.db = (dir / "history.sqlite").string();
  o.out_dir = dir / "trend";
  o.by = TrendGrouping::kDay;
  const TrendResult r = RunTrend(o);
  EXPECT_EQ(r.lenses, 26u);
  EXPECT_EQ(r.groups.size(), 3u);
  // all, and two days: pv_um, rms_um and zernike_rms_um each.
  EXPECT_EQ(r.charts_written, 9u);
  for (const TrendGroup& g : r.groups)
    for (const TrendSeries& s : g.series)
      EXPECT_GT(std::filesystem::file_size(o.out_dir / s.chart_file), 1000u) << s.chart_file;
  EXPECT_GT(std::filesystem::file_size(r.yield_png), 1000u);
  std::ifstream csv(r.capability_csv);
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header, "group,criterion,n,mean,s,cp,cpk,pp,ppk");
  std::string first;
  std::getline(csv, first);
  // The criteria in the figures table's order (rms_um before pv_um, as in summary.csv).
  EXPECT_EQ(first.substr(0, 14), "all,rms_um,26,");
  // A day's 13 lenses are below the least count for indices: n, mean and s, no index.
  bool day_row = false;
  for (std::string line; std::getline(csv, line);)
    if (line.rfind("2026-12-14,pv_um,13,", 0) == 0) {
      day_row = true;
      EXPECT_NE(line.substr(20, 1), ",") << line;  // the mean
      EXPECT_EQ(line.substr(line.size() - 4), ",,,,") << line;
    }
  EXPECT_TRUE(day_row);
  // The charts were staged and put in place: no staging folder is left.
  EXPECT_FALSE(std::filesystem::exists(o.out_dir / ".charts.staging"));
  std::stringstream page;
  page << std::ifstream(r.html).rdbuf();
  EXPECT_NE(page.str().find("charts/g01-2026-12-14-pv_um.png"), std::string::npos);
  EXPECT_EQ(page.str().find("<script"), std::string::npos);
  ASSERT_EQ(r.reasons.size(), 1u);
  EXPECT_EQ(r.reasons[0].reason, "pv_um exceeds its limit");
}

// Issue 33.5: the reasons table lists the fails first, then what could not be decided, however
// many more of those there are.
TEST(Trend, ReasonsListFailsBeforeIndeterminates) {
  const std::filesystem::path dir = testing::ScratchDir();
  {
    History history(dir / "history.sqlite");
    for (int i = 0; i < 6; ++i) {
      HistoryRecord r = Row(Str("L", i), "2026-12-14", i == 0 ? Verdict::kFail : Verdict::kIndeterminate, 3);
      if (i > 0) r.reason = "cylinder_dpt 0.2 within its guard band of the limit 0.25 (U 0.07)";
      history.Record(r);
    }
  }
  TrendOptions o;
  o.db = (dir / "history.sqlite").string();
  o.out_dir = dir / "trend";
  const TrendResult r = RunTrend(o);
  ASSERT_EQ(r.reasons.size(), 2u);
  EXPECT_EQ(r.reasons[0].verdict, Verdict::kFail);
  EXPECT_EQ(r.reasons[0].lenses, 1u);
  EXPECT_EQ(r.reasons[1].verdict, Verdict::kIndeterminate);
  EXPECT_EQ(r.reasons[1].lenses, 5u);
}

// Issue 33.5: each control chart's point carries its lens in trend.html, a hover title over the
// chart as shown (an image map), at the place the PNG has the point.
TEST(Trend, ControlChartPointsNameTheirLenses) {
  const std::filesystem::path dir = testing::ScratchDir();
  std::vector<HistoryRecord> rows;
  for (int i = 0; i < 4; ++i) rows.push_back(Row(Str("LENS-", i), "2026-12-14", Verdict::kPass, 2 + i));
  TrendOptions o = Options();
  o.out_dir = dir / "trend";
  TrendResult r = ComputeTrend(rows, o);
  WriteTrend(r, o);
  const TrendSeries* pv = Find(r.groups.front(), "pv_um");
  ASSERT_NE(pv, nullptr);
  ASSERT_EQ(pv->chart_points_px.size(), 4u);
  // In check order left to right; the largest value highest (smallest y).
  for (size_t i = 1; i < 4; ++i) EXPECT_GT(pv->chart_points_px[i].first, pv->chart_points_px[i - 1].first);
  EXPECT_LT(pv->chart_points_px[3].second, pv->chart_points_px[0].second);
  std::stringstream page;
  page << std::ifstream(o.out_dir / "trend.html").rdbuf();
  const std::string html = page.str();
  for (int i = 0; i < 4; ++i)
    EXPECT_NE(html.find(Str("title=\"LENS-", i, " (2026-12-14): pv_um ", 2 + i, "\"")),
              std::string::npos)
        << i;
  EXPECT_NE(html.find("usemap=\"#points-"), std::string::npos);
  // The area sits where the point is in the picture shown at 450 of chart_width_px.
  const double k = 450.0 / o.chart_width_px;
  EXPECT_NE(html.find(Str("coords=\"", std::lround(k * pv->chart_points_px[0].first), ",",
                          std::lround(k * pv->chart_points_px[0].second), ",5\"")),
            std::string::npos);
}

// Names in the database never choose a path: a figure or station named like a path stays a
// file inside charts/.
TEST(Trend, NamesFromTheDatabaseStayInsideTheOutputFolder) {
  const std::filesystem::path dir = testing::ScratchDir();
  std::vector<HistoryRecord> rows;
  for (int i = 0; i < 3; ++i) {
    rows.push_back(Row(Str("L", i), "2026-12-14", Verdict::kPass, 2 + i, "../../st"));
    rows.back().figures_json = "{\"../../evil\":1,\"..\":2,\"a/b\":3}";
  }
  TrendOptions o = Options();
  o.out_dir = dir / "trend";
  TrendResult r = ComputeTrend(rows, o);
  WriteTrend(r, o);
  size_t files = 0;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    ++files;
    const std::string rel = std::filesystem::relative(e.path(), o.out_dir).string();
    // One of the three files, or a file right inside charts/ (one slash).
    const bool chart = rel.rfind("charts/", 0) == 0 && rel.find('/', 7) == std::string::npos;
    EXPECT_TRUE(rel == "capability.csv" || rel == "trend.html" || rel == "yield.png" || chart)
        << rel;
  }
  // all and the one station: pv_um, rms_um and the three figures each.
  EXPECT_EQ(r.charts_written, 10u);
  EXPECT_EQ(files, 13u);
}

// Issue 26.4: the first day of a plant. Three checks with equal figures (the same files under
// three lens ids) made the chart's value axis a few ulps wide, and its ticks an endless list
// (std::bad_alloc); one lens has no moving range at all. Both give charts that say why their
// limits are missing or coincide.
TEST(Trend, OneLensOrEqualValuesGiveChartsThatSayWhyTheyHaveNoLimits) {
  const std::filesystem::path dir = testing::ScratchDir();
  for (const size_t n : {1u, 3u}) {
    std::vector<HistoryRecord> rows;
    for (size_t i = 0; i < n; ++i) {
      rows.push_back(Row(Str("L", i), "2026-12-14", Verdict::kPass, 2.07384329134519));
      rows.back().figures_json = "{\"zernike_rms_um\":0.3085839113929681}";
    }
    TrendOptions o = Options(TrendGrouping::kDesign);
    o.out_dir = dir / Str("trend", n);
    TrendResult r = ComputeTrend(rows, o);
    WriteTrend(r, o);
    EXPECT_EQ(r.charts_written, 6u);  // all and the design: pv_um, rms_um, zernike_rms_um
    const TrendSeries* pv = Find(r.groups[0], "pv_um");
    ASSERT_NE(pv, nullptr);
    EXPECT_GT(std::filesystem::file_size(o.out_dir / pv->chart_file), 1000u);
    std::stringstream page;
    page << std::ifstream(r.html).rdbuf();
    EXPECT_NE(page.str().find(n == 1 ? "one lens: no moving range and no control limits"
                                     : "every value equal: moving range 0"),
              std::string::npos)
        << n;
  }
}

}  // namespace
}  // namespace lensqc::qc
