// Every break of every table: just below, at and just above it (steps are "up to and including"
// their bound unless the step says otherwise).
#include "qc/lens/standards.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/errors.h"

namespace lensqc::qc {
namespace {

constexpr double kEps = 1e-6;

// Expects `table` to give `below` just below `bound`, `at` at it and `above` just above it
// (NaN: no tolerance). Percentages are checked as the value they give.
void ExpectBreak(const ToleranceTable& table,
                 double bound,
                 double below,
                 double at,
                 double above,
                 const char* what) {
  auto check = [&](double x, double expected) {
    const double got = LookupTolerance(table, x);
    if (std::isnan(expected))
      EXPECT_TRUE(std::isnan(got)) << what << " at " << x << ": " << got;
    else
      EXPECT_NEAR(got, expected, 1e-9) << what << " at " << x;
    const double neg = LookupTolerance(table, -x);  // tables are read by |x|
    if (std::isnan(expected))
      EXPECT_TRUE(std::isnan(neg));
    else
      EXPECT_NEAR(neg, expected, 1e-9) << what << " at " << -x;
  };
  check(bound - kEps, below);
  check(bound, at);
  check(bound + kEps, above);
}

TEST(Standards, AnsiSingleVision) {
  const StandardTables& t = Tables(Standard::kAnsiZ80_1_2015, LensType::kSingleVision);
  EXPECT_EQ(t.name, "ansi-z80.1-2015");
  ExpectBreak(t.sphere, 6.50, 0.13, 0.13, 0.02 * (6.50 + kEps), "sphere");
  EXPECT_NEAR(LookupTolerance(t.sphere, 10.0), 0.20, 1e-12);
  EXPECT_NEAR(LookupTolerance(t.sphere, 0.0), 0.13, 1e-12);
  const ToleranceTable& cyl = t.cylinder.at(0).by_cylinder;
  ExpectBreak(cyl, 2.00, 0.13, 0.13, 0.15, "cylinder");
  ExpectBreak(cyl, 4.50, 0.15, 0.15, 0.04 * (4.50 + kEps), "cylinder");
  EXPECT_NEAR(CylinderTolerance(t, 12.0, 1.0), 0.13, 1e-12);  // one row for every power
  EXPECT_NEAR(CylinderTolerance(t, 12.0, 5.0), 0.20, 1e-12);
}

TEST(Standards, AnsiProgressive) {
  const StandardTables& t = Tables(Standard::kAnsiZ80_1_2015, LensType::kProgressive);
  ExpectBreak(t.sphere, 8.00, 0.16, 0.16, 0.02 * (8.00 + kEps), "sphere");
  const ToleranceTable& cyl = t.cylinder.at(0).by_cylinder;
  ExpectBreak(cyl, 2.00, 0.16, 0.16, 0.18, "cylinder");
  ExpectBreak(cyl, 3.50, 0.18, 0.18, 0.05 * (3.50 + kEps), "cylinder");
  ExpectBreak(t.addition, 4.00, 0.12, 0.12, 0.18, "addition");
}

TEST(Standards, AnsiAxisStartsAt0_12Dioptres) {
  for (LensType type : {LensType::kSingleVision, LensType::kProgressive}) {
    const ToleranceTable& a = Tables(Standard::kAnsiZ80_1_2015, type).axis_deg;
    const double none = std::nan("");
    ExpectBreak(a, 0.12, none, 14, 14, "axis");  // "below 0.12 D none": 0.12 D itself has one
    ExpectBreak(a, 0.25, 14, 14, 7, "axis");
    ExpectBreak(a, 0.50, 7, 7, 5, "axis");
    ExpectBreak(a, 0.75, 5, 5, 3, "axis");
    ExpectBreak(a, 1.50, 3, 3, 2, "axis");
    EXPECT_TRUE(std::isnan(LookupTolerance(a, 0.0)));
    EXPECT_NEAR(LookupTolerance(a, 6.0), 2, 1e-12);
  }
}

TEST(Standards, Iso21987Table1MeridianPower) {
  const StandardTables& t = Tables(Standard::kIso21987_2017, LensType::kSingleVision);
  EXPECT_EQ(&t, &Tables(Standard::kIso21987_2017, LensType::kProgressive));
  ExpectBreak(t.sphere, 3, 0.12, 0.12, 0.12, "sphere");
  ExpectBreak(t.sphere, 6, 0.12, 0.12, 0.12, "sphere");
  ExpectBreak(t.sphere, 9, 0.12, 0.12, 0.18, "sphere");
  ExpectBreak(t.sphere, 12, 0.18, 0.18, 0.25, "sphere");
  ExpectBreak(t.sphere, 20, 0.25, 0.25, 0.37, "sphere");
  ExpectBreak(t.addition, 4.00, 0.12, 0.12, 0.18, "addition");
}

TEST(Standards, Iso21987Table1CylinderByRowAndColumn) {
  const StandardTables& t = Tables(Standard::kIso21987_2017, LensType::kSingleVision);
  const double none = std::nan("");
  // Rows up to 3, 6, 9, 12, 20 D and above; columns up to 0.75, 4, 6 D and above.
  const double table[6][4] = {{0.09, 0.12, 0.18, none}, {0.12, 0.12, 0.18, 0.25},
                              {0.12, 0.18, 0.18, 0.25}, {0.12, 0.18, 0.25, 0.25},
                              {0.18, 0.25, 0.25, 0.25}, {0.25, 0.25, 0.37, 0.37}};
  const double rows[6] = {3, 6, 9, 12, 20, 30};
  const double columns[3] = {0.75, 4, 6};
  for (int r = 0; r < 6; ++r) {
    ASSERT_EQ(t.cylinder.size(), 6u);
    ExpectBreak(t.cylinder[r].by_cylinder, columns[0], table[r][0], table[r][0], table[r][1],
                "cylinder");
    ExpectBreak(t.cylinder[r].by_cylinder, columns[1], table[r][1], table[r][1], table[r][2],
                "cylinder");
    ExpectBreak(t.cylinder[r].by_cylinder, columns[2], table[r][2], table[r][2], table[r][3],
                "cylinder");
    if (r < 5) {  // the row bound itself belongs to the row, just above it to the next
      EXPECT_NEAR(CylinderTolerance(t, rows[r], 0.5), table[r][0], 1e-12) << rows[r];
      EXPECT_NEAR(CylinderTolerance(t, -rows[r], 0.5), table[r][0], 1e-12) << rows[r];
      EXPECT_NEAR(CylinderTolerance(t, rows[r] + kEps, 0.5), table[r + 1][0], 1e-12) << rows[r];
      EXPECT_NEAR(CylinderTolerance(t, rows[r] - kEps, 5.0), table[r][2], 1e-12) << rows[r];
    }
  }
}

TEST(Standards, Iso21987Table3Axis) {
  const ToleranceTable& a = Tables(Standard::kIso21987_2017, LensType::kSingleVision).axis_deg;
  const double none = std::nan("");
  ExpectBreak(a, 0.125, none, 16, 16, "axis");
  ExpectBreak(a, 0.25, 16, 16, 9, "axis");
  ExpectBreak(a, 0.50, 9, 9, 6, "axis");
  ExpectBreak(a, 0.75, 6, 6, 4, "axis");
  ExpectBreak(a, 1.50, 4, 4, 3, "axis");
  ExpectBreak(a, 2.50, 3, 3, 2, "axis");
}

TEST(Standards, ParseNamesAndRejectOthers) {
  EXPECT_EQ(ParseStandard("ansi-z80.1-2015"), Standard::kAnsiZ80_1_2015);
  EXPECT_EQ(ParseStandard("iso-21987-2017"), Standard::kIso21987_2017);
  EXPECT_EQ(ParseLensType("progressive"), LensType::kProgressive);
  EXPECT_EQ(ParseLensType("single-vision"), LensType::kSingleVision);
  EXPECT_STREQ(ToString(ParseStandard(ToString(Standard::kIso21987_2017))), "iso-21987-2017");
  try {
    ParseStandard("ansi");
    FAIL();
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("--standard"), std::string::npos);
  }
  EXPECT_THROW(ParseLensType("bifocal"), InvalidInputError);
  EXPECT_TRUE(std::isnan(LookupTolerance(
      Tables(Standard::kIso21987_2017, LensType::kSingleVision).sphere, std::nan(""))));
}

}  // namespace
}  // namespace lensqc::qc
