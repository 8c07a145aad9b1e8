// The SPC arithmetic against answers worked out by hand: I-MR limits, the two run rules, and
// Cp/Cpk/Pp/Ppk for one- and two-sided tolerances.
#include "core/spc.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "core/errors.h"

namespace lensqc::spc {
namespace {

// 10, 12, 11, 13, 12: mean 11.6; moving ranges 2, 1, 2, 1, MR-bar 1.5; limits
// 11.6 +- 2.66 * 1.5 = 11.6 +- 3.99; MR UCL 3.267 * 1.5 = 4.9005; sigma 1.5 / 1.128.
TEST(IndividualsChart, LimitsOfASmallSeries) {
  const IndividualsChart c = MakeIndividualsChart({10, 12, 11, 13, 12});
  EXPECT_DOUBLE_EQ(c.centre, 11.6);
  ASSERT_EQ(c.moving_ranges, (std::vector<double>{2, 1, 2, 1}));
  EXPECT_DOUBLE_EQ(c.mr_bar, 1.5);
  EXPECT_NEAR(c.ucl, 15.59, 1e-12);
  EXPECT_NEAR(c.lcl, 7.61, 1e-12);
  EXPECT_NEAR(c.mr_ucl, 4.9005, 1e-12);
  EXPECT_NEAR(c.sigma_within, 1.5 / 1.128, 1e-12);
  EXPECT_EQ(c.RuleBreaks(), 0u);
}

TEST(IndividualsChart, OneValueHasNoLimits) {
  const IndividualsChart c = MakeIndividualsChart({3});
  EXPECT_DOUBLE_EQ(c.centre, 3);
  EXPECT_TRUE(c.moving_ranges.empty());
  EXPECT_TRUE(std::isnan(c.ucl));
  EXPECT_TRUE(std::isnan(c.mr_ucl));
  EXPECT_EQ(c.beyond_limits.size(), 1u);
}

TEST(IndividualsChart, RefusesNonFiniteValues) {
  EXPECT_THROW(MakeIndividualsChart({1, NAN, 2}), InvalidInputError);
}

// Nineteen points alternating 0 and 1 (0 first and last) and then one at 10: mean
// (9 + 10) / 20 = 0.95; moving ranges eighteen of 1 and the last one 10, MR-bar 28 / 19;
// UCL = 0.95 + 2.66 * 28 / 19 = 4.87: 10 is beyond it, and its moving range 10 is above
// 3.267 * 28 / 19 = 4.81.
TEST(IndividualsChart, MarksAPointBeyondThreeSigma) {
  std::vector<double> v;
  for (int i = 0; i < 19; ++i) v.push_back(i % 2);
  v.push_back(10);
  const IndividualsChart c = MakeIndividualsChart(v);
  EXPECT_DOUBLE_EQ(c.centre, 0.95);
  EXPECT_NEAR(c.mr_bar, 28.0 / 19, 1e-12);
  EXPECT_NEAR(c.ucl, 0.95 + 2.66 * 28.0 / 19, 1e-12);
  for (size_t i = 0; i < v.size(); ++i) EXPECT_EQ(c.beyond_limits[i], i == 19) << "point " << i;
  for (size_t i = 0; i < c.moving_ranges.size(); ++i)
    EXPECT_EQ(c.mr_beyond_limit[i], i == 18) << "moving range " << i;
  EXPECT_EQ(c.RuleBreaks(), 1u);
}

TEST(RunsOnOneSide, TheEighthAndLaterPointsOfARunAreMarked) {
  // Nine above 0, then one below, then seven above: only the 8th and 9th points are marked.
  std::vector<double> v(9, 1.0);
  v.push_back(-1);
  for (int i = 0; i < 7; ++i) v.push_back(1);
  const std::vector<bool> r = RunsOnOneSide(v, 0.0);
  for (size_t i = 0; i < v.size(); ++i) EXPECT_EQ(r[i], i == 7 || i == 8) << "point " << i;
}

TEST(RunsOnOneSide, APointOnTheCentreLineEndsARun) {
  std::vector<double> v(7, -2.0);
  v.push_back(0);  // on the line
  for (int i = 0; i < 7; ++i) v.push_back(-2);
  for (bool b : RunsOnOneSide(v, 0.0)) EXPECT_FALSE(b);
  v[7] = -1;  // now fifteen in a row below: points 8..15 are marked
  const std::vector<bool> r = RunsOnOneSide(v, 0.0);
  for (size_t i = 0; i < v.size(); ++i) EXPECT_EQ(r[i], i >= 7) << "point " << i;
}

// Thirty points alternating 9 and 11: mean 10, every moving range 2, so sigma within is
// 2 / 1.128 and 6 sigma within is 12 / 1.128; s = sqrt(30 / 29) = 1.0170952554312156.
std::vector<double> Alternating() {
  std::vector<double> v;
  for (int i = 0; i < 30; ++i) v.push_back(i % 2 ? 11 : 9);
  return v;
}

TEST(Capability, TwoSidedToleranceCentred) {
  const Capability c = ComputeCapability(Alternating(), {4, 16});
  EXPECT_EQ(c.n, 30u);
  EXPECT_TRUE(c.enough);
  EXPECT_DOUBLE_EQ(c.mean, 10);
  EXPECT_NEAR(c.s, 1.0170952554312156, 1e-12);
  EXPECT_NEAR(c.sigma_within, 2 / 1.128, 1e-12);
  EXPECT_NEAR(c.cp, 1.128, 1e-12);   // 12 / (12 / 1.128)
  EXPECT_NEAR(c.cpk, 1.128, 1e-12);  // centred: Cpk = Cp
  EXPECT_NEAR(c.pp, 1.96638416050035, 1e-12);
  EXPECT_NEAR(c.ppk, 1.96638416050035, 1e-12);
}

TEST(Capability, TwoSidedToleranceOffCentre) {
  // LSL 2, USL 16: Cp = 14 / (6 sigma), Cpk from the nearer USL = 6 / (3 sigma).
  const Capability c = ComputeCapability(Alternating(), {2, 16});
  EXPECT_NEAR(c.cp, 1.316, 1e-12);
  EXPECT_NEAR(c.cpk, 1.128, 1e-12);
  EXPECT_NEAR(c.pp, 2.2941148539170753, 1e-12);
  EXPECT_NEAR(c.ppk, 1.96638416050035, 1e-12);
}

TEST(Capability, UpperOnlyToleranceHasNoCpOrPp) {
  Specification upper;
  upper.usl = 16;
  const Capability c = ComputeCapability(Alternating(), upper);
  EXPECT_TRUE(std::isnan(c.cp));
  EXPECT_TRUE(std::isnan(c.pp));
  EXPECT_NEAR(c.cpk, 1.128, 1e-12);  // (16 - 10) / (3 * 2 / 1.128)
  EXPECT_NEAR(c.ppk, 1.96638416050035, 1e-12);
}

TEST(Capability, FewerThanTheLeastCountGivesNoIndices) {
  std::vector<double> v = Alternating();
  v.resize(24);
  const Capability c = ComputeCapability(v, {4, 16});
  EXPECT_FALSE(c.enough);
  EXPECT_EQ(c.n, 24u);
  EXPECT_DOUBLE_EQ(c.mean, 10);
  EXPECT_TRUE(std::isfinite(c.s));
  EXPECT_TRUE(std::isnan(c.cp) && std::isnan(c.cpk) && std::isnan(c.pp) && std::isnan(c.ppk));
}

TEST(Capability, NoToleranceOrNoSpreadGivesNoIndices) {
  const Capability none = ComputeCapability(Alternating(), {});
  EXPECT_TRUE(std::isnan(none.cpk) && std::isnan(none.ppk));
  EXPECT_NEAR(none.s, 1.0170952554312156, 1e-12);
  const Capability flat = ComputeCapability(std::vector<double>(30, 5.0), {0, 10});
  EXPECT_DOUBLE_EQ(flat.s, 0);
  EXPECT_TRUE(std::isnan(flat.cp) && std::isnan(flat.cpk) && std::isnan(flat.ppk));
}

}  // namespace
}  // namespace lensqc::spc
