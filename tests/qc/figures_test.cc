// The result figures table (qc/check/figures.h): its rows are consistent, the lists derived
// from it keep today's names and order, and its offered places are named.
#include "qc/check/figures.h"

#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <sstream>
#include <stdexcept>

#include "core/log.h"
#include "qc/check/options.h"

namespace lensqc::qc {
namespace {

std::vector<std::string> FigureNamesAt(FigureOffer where) {
  std::vector<std::string> out;
  for (const FigureSpec* f : FiguresOffered(where)) out.emplace_back(f->name);
  return out;
}

TEST(Figures, RowsAreUniqueAndComplete) {
  std::set<std::string_view> names;
  for (const FigureSpec& f : ResultFigureTable()) {
    EXPECT_TRUE(names.insert(f.name).second) << f.name << " twice";
    EXPECT_FALSE(f.meaning.empty()) << f.name;
    EXPECT_NE(f.offered, 0u) << f.name;
    // A scalar has its accessor, a family's row its family, placeholder and accessor.
    if (f.family) {
      EXPECT_EQ(f.value, nullptr) << f.name;
      EXPECT_NE(f.instance_value, nullptr) << f.name;
      EXPECT_NE(f.name.find(f.family->placeholder), std::string_view::npos) << f.name;
    } else {
      EXPECT_NE(f.value, nullptr) << f.name;
    }
    // A tolerance is an option of the options table.
    if (!f.tolerance.empty()) {
      EXPECT_NE(FindOption(f.tolerance), nullptr) << f.tolerance;
    }
    // What the index and the station line show has a heading and a sensible precision.
    if (f.Offered(kInIndex)) {
      EXPECT_FALSE(f.label.empty()) << f.name;
    }
    EXPECT_GE(f.decimals, 0) << f.name;
    // A history column that is a count is in every row (INTEGER NOT NULL).
    if (f.Offered(kInHistoryColumn) && f.kind == FigureKind::kCount) {
      EXPECT_TRUE(f.InEveryRow()) << f.name;
    }
  }
}

TEST(Figures, AFamilysRowsAreConsecutive) {
  const std::vector<FigureSpec>& t = ResultFigureTable();
  std::set<const FigureFamily*> closed;
  for (size_t i = 0; i < t.size(); ++i) {
    if (!t[i].family) continue;
    EXPECT_FALSE(closed.count(t[i].family)) << t[i].name << ": its family began earlier";
    if (i + 1 == t.size() || t[i + 1].family != t[i].family) closed.insert(t[i].family);
  }
}

// The lists other code and users read keep their names and order (summary.csv's fixed figure
// columns, the history's columns, the index's columns).
TEST(Figures, DerivedListsKeepTodaysNamesAndOrder) {
  EXPECT_EQ(FigureNamesAt(kInSummary),
            (std::vector<std::string>{"rms_um", "pv_um", "mean_sphere_p95_dpt",
                                      "cylinder_p95_dpt", "outliers", "points_used",
                                      "points_read", "check_seconds"}));
  EXPECT_EQ(FigureNamesAt(kInHistoryColumn),
            (std::vector<std::string>{"rms_um", "pv_um", "min_um", "max_um",
                                      "mean_sphere_p95_dpt", "cylinder_p95_dpt", "outliers",
                                      "points_used", "points_read", "check_seconds"}));
  std::vector<std::string> headings;
  for (const FigureSpec* f : FiguresOffered(kInIndex)) headings.push_back(f->Heading());
  EXPECT_EQ(headings, (std::vector<std::string>{"RMS (\u00b5m)", "PV (\u00b5m)",
                                                "mean sphere dev. P95 (D)",
                                                "cylinder dev. P95 (D)", "outliers", "points",
                                                "time (s)"}));
  // Each trend limit is the tolerance that judges the figure.
  EXPECT_EQ(FindFigure("mean_sphere_p95_dpt")->tolerance, "mean_sphere_dpt");
  EXPECT_EQ(FindFigure("pv_um")->tolerance, "pv_um");
  EXPECT_EQ(FigureNameList(kInStationLine), "rms_um, pv_um, mean_sphere_p95_dpt, cylinder_p95_dpt");
}

TEST(Figures, ValuesFollowTheVerdict) {
  CheckResult r;
  r.verdict = Verdict::kFail;
  r.deviation.rms_um = 1.5;
  r.points_read = 120;
  r.seconds = 2.5;
  const FigureValues v = HistoryFigureValues(r);
  EXPECT_EQ(v.Get("rms_um"), 1.5);
  EXPECT_EQ(v.Get("points_read"), 120);
  EXPECT_EQ(v.Get("check_seconds"), 2.5);
  // An error has no measured figure, but its counts and time.
  r.verdict = Verdict::kError;
  const FigureValues e = HistoryFigureValues(r);
  EXPECT_TRUE(std::isnan(e.Get("rms_um")));
  EXPECT_EQ(e.Get("points_read"), 120);
  EXPECT_EQ(e.Get("check_seconds"), 2.5);
  // Unset: NaN, a figure every row has 0.
  const FigureValues unset;
  EXPECT_TRUE(std::isnan(unset.Get("pv_um")));
  EXPECT_EQ(unset.Get("outliers"), 0);
  EXPECT_EQ(unset.Get("check_seconds"), 0);
  EXPECT_THROW(unset.Get("zernike_defocus_um"), std::logic_error);  // not a history column
}

TEST(Figures, LensLevelFiguresOnlyForTheStagesThatRan) {
  CheckResult r;
  r.verdict = Verdict::kPass;
  EXPECT_TRUE(CheckFigureColumns(r).empty());
  Placement p;
  p.prism_dpt.value = 0.25;
  p.axis_error_deg.determined = false;
  r.lens_placement = p;
  const auto cols = CheckFigureColumns(r);
  ASSERT_EQ(cols.size(), 6u);
  EXPECT_EQ(cols[0].first, "placement_axis_error_deg");
  EXPECT_TRUE(std::isnan(cols[0].second));
  EXPECT_EQ(cols[4].first, "placement_prism_dpt");
  EXPECT_EQ(cols[4].second, 0.25);
}

TEST(Figures, AFamilyIsListedInstanceByInstance) {
  CheckResult r;
  ReferencePowerResult ref;
  ref.points.resize(2);
  ref.points[0].name = "DRP";
  ref.points[1].name = "NRP";
  ref.points[1].fitted = true;
  ref.points[1].xy_mm = Vec2(0, -14);
  ref.points[1].measured.mean_sphere_dpt = 2.0;
  ref.zones.resize(1);
  ref.zones[0].name = "DRP";
  r.reference_power = ref;
  const auto cols = CheckFigureColumns(r);
  ASSERT_EQ(cols.size(), 2u * 13u + 1u + 3u);
  EXPECT_EQ(cols[0].first, "DRP.x_mm");
  EXPECT_EQ(cols[12].first, "DRP.count");
  EXPECT_EQ(cols[13].first, "NRP.x_mm");
  EXPECT_EQ(cols[14].first, "NRP.y_mm");
  EXPECT_EQ(cols[14].second, -14);
  EXPECT_TRUE(std::isnan(cols[3].second));  // DRP's fit failed: no measured figure
  EXPECT_EQ(cols[16].second, 2.0);          // NRP.measured_mean_sphere_dpt
  EXPECT_EQ(cols[26].first, "addition_error_dpt");
  EXPECT_EQ(cols[27].first, "DRP.zone_max_abs_mean_sphere_error_dpt");
  EXPECT_EQ(cols.back().first, "DRP.zone_count");
}

// Where a figure is offered, in words (the `lensqc tables figures` column and docs/figures.md).
TEST(Figures, OfferedTextNamesEveryPlaceAndTheTrendLimit) {
  const FigureSpec& p95 = *FiguresOffered(kInTrend)[2];
  const std::string text = FigureOfferedText(p95);
  EXPECT_NE(text.find("history column"), std::string::npos) << text;
  EXPECT_NE(text.find(Str("trend (limit: tolerance `", p95.tolerance, "`)")), std::string::npos)
      << text;
  for (const FigureSpec& f : ResultFigureTable())
    EXPECT_FALSE(FigureOfferedText(f).empty()) << f.name;
}

}  // namespace
}  // namespace lensqc::qc
