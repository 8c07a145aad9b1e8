// The one median, the one quantile and the one MAD-based robust sigma.
#include "core/statistics.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "test_util.h"

namespace lensqc {
namespace {

TEST(Median, OddEvenAndEmpty) {
  EXPECT_EQ(Median({3.0, 1.0, 2.0}), 2.0);
  EXPECT_EQ(Median({4.0, 1.0, 3.0, 2.0}), 3.0);  // the upper of the two middle values
  EXPECT_EQ(Median({7.0}), 7.0);
  EXPECT_TRUE(std::isnan(Median({})));
}

TEST(Median, DoesNotDependOnOrderAndIgnoresOutliers) {
  std::vector<double> v = {5, 1, 4, 2, 3, 1e9};
  const double m = Median(v);
  std::reverse(v.begin(), v.end());
  EXPECT_EQ(Median(v), m);
  EXPECT_EQ(m, 4.0);
}

TEST(Quantile, NearestRank) {
  const std::vector<double> v = {5, 1, 4, 2, 3, 6, 7, 8, 9, 10};
  EXPECT_EQ(Quantile(v, 0.0), 1.0);
  EXPECT_EQ(Quantile(v, 0.5), 5.0);
  EXPECT_EQ(Quantile(v, 0.95), 10.0);  // rank ceil(9.5) = 10
  EXPECT_EQ(Quantile(v, 0.9), 9.0);
  EXPECT_EQ(Quantile(v, 1.0), 10.0);
  EXPECT_TRUE(std::isnan(Quantile({}, 0.5)));
}

TEST(MadSigma, EstimatesTheSigmaOfGaussianData) {
  auto rng = testing::Rng(7);
  std::normal_distribution<double> gauss(10.0, 2.0);
  std::vector<double> v(200001);
  for (double& x : v) x = gauss(rng);
  double median = 0;
  EXPECT_NEAR(MadSigma(v, &median), 2.0, 0.02);
  EXPECT_NEAR(median, 10.0, 0.02);
}

TEST(MadSigma, KnownAnswerAndEmpty) {
  // median 3, |v - 3| = {2, 1, 0, 1, 97}: MAD 1.
  EXPECT_DOUBLE_EQ(MadSigma({1, 2, 3, 4, 100}), kMadToSigma);
  EXPECT_TRUE(std::isnan(MadSigma({})));
  double median = 0;
  EXPECT_TRUE(std::isnan(MadSigma({}, &median)));
  EXPECT_TRUE(std::isnan(median));
}

}  // namespace
}  // namespace lensqc
