// The metrology stages of a check alone, against known answers: coverage of a disc, statistics,
// form, power sites, local outliers and noise, the uncertainty of an RMS.
#include "metrology/deviation_field.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "common/analytic_surfaces.h"
#include "common/raster.h"
#include "core/neighbor_index.h"
#include "metrology/power_deviation.h"

namespace lensqc::metrology {
namespace {

using testing::Raster;

TEST(Coverage, AWholeRasterCoversItsAperture) {
  const Coverage c = ComputeCoverage(Raster(60), {60, 0, 0.9});
  EXPECT_NEAR(c.spacing_mm, 1.0, 1e-9);  // the raster step
  EXPECT_GT(c.fraction, 0.99);
  EXPECT_TRUE(c.sufficient);
  EXPECT_NEAR(c.aperture_area_mm2, M_PI * 900, 1e-9);
}

TEST(Coverage, ALargerApertureIsCoveredByTheAreaRatio) {
  // 60 mm measured, 72 mm asked: (60 / 72)^2 = 69 %, plus the reach beyond the last ring.
  const Coverage c = ComputeCoverage(Raster(60), {72, 0, 0.9});
  // A raster's edge is not a full ring: it reaches about 30.5 mm, not 31.
  EXPECT_NEAR(c.fraction, (30.5 * 30.5) / (36.0 * 36.0), 0.01);
  EXPECT_FALSE(c.sufficient);
}

TEST(Coverage, TheCentreOrHalfALensIsNotTheLens) {
  const Coverage centre = ComputeCoverage(Raster(10), {60, 0, 0.9});
  EXPECT_LT(centre.fraction, 0.05);
  EXPECT_FALSE(centre.sufficient);
  const auto upper = Raster(60, Vec2::Zero(), [](double, double y) { return y > 0; });
  const Coverage half = ComputeCoverage(upper, {60, 0, 0.9});
  EXPECT_NEAR(half.fraction, 0.5, 0.03);
  EXPECT_FALSE(half.sufficient);
}

TEST(Coverage, AHoleShowsAndTheThresholdIsAnOption) {
  // A 20 mm hole in a 60 mm aperture: 1 - (19/60)^2 (the reach narrows the hole by 1 mm).
  const auto holed = Raster(60, Vec2::Zero(), [](double x, double y) { return x * x + y * y > 100; });
  const Coverage c = ComputeCoverage(holed, {60, 0, 0.9});
  EXPECT_NEAR(c.fraction, 1.0 - (9.0 * 9.0) / 900.0, 0.01);
  EXPECT_TRUE(c.sufficient);
  EXPECT_FALSE(ComputeCoverage(holed, {60, 0, 0.95}).sufficient);
}

TEST(Coverage, RandomPointsOfTheRasterDensityCoverMostOfIt) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-30, 30);
  std::vector<Vec2> xy;
  while (xy.size() < 2800) {
    const Vec2 p(u(rng), u(rng));
    if (p.norm() <= 30) xy.push_back(p);
  }
  const Coverage c = ComputeCoverage(xy, {60, 0, 0.9});
  EXPECT_GT(c.fraction, 0.93);
}

TEST(Statistics, KnownFiguresAndNothingForAnEmptySet) {
  const DeviationStats s = ComputeDeviationStats({-1, 0, 1, 2});
  EXPECT_EQ(s.count, 4u);
  EXPECT_DOUBLE_EQ(s.pv_um, 3.0);
  EXPECT_DOUBLE_EQ(s.mean_um, 0.5);
  EXPECT_DOUBLE_EQ(s.rms_um, std::sqrt(6.0 / 4));
  EXPECT_DOUBLE_EQ(s.min_um, -1);
  EXPECT_DOUBLE_EQ(s.max_um, 2);
  const DeviationStats empty = ComputeDeviationStats({});
  EXPECT_EQ(empty.count, 0u);
  EXPECT_TRUE(std::isnan(empty.pv_um));
  EXPECT_TRUE(std::isnan(empty.rms_um));
}

TEST(Form, ASphereTermIsTheSagittaErrorAndLeavesNoIrregularity) {
  std::vector<Vec3> pos;
  std::vector<double> d;
  for (const Vec2& p : Raster(40)) {
    pos.emplace_back(p.x(), p.y(), 0);
    d.push_back(0.3 + 0.01 * p.x() - 0.02 * p.y() + 0.004 * p.squaredNorm());
  }
  const FormStats f = ComputeForm(pos, d);
  EXPECT_NEAR(f.aperture_radius_mm, 20.0, 1e-12);
  EXPECT_NEAR(f.sagitta_error_um, 0.004 * 400, 1e-9);
  EXPECT_LT(f.irregularity_pv_um, 1e-9);
  // Astigmatism is irregular: it stays.
  for (size_t i = 0; i < d.size(); ++i) d[i] += 0.002 * (pos[i].x() * pos[i].x() - pos[i].y() * pos[i].y());
  EXPECT_NEAR(ComputeForm(pos, d).irregularity_pv_um, 2 * 0.002 * 400, 0.05);
}

TEST(PowerSites, ASparseRasterKeepsEveryPointADenseOneOnePerCell) {
  std::vector<Vec3> sparse;
  for (const Vec2& p : Raster(20)) sparse.emplace_back(p.x() + 0.01, p.y() + 0.01, 0);
  const PowerSites s = BinPowerSites(sparse, 0.5);
  EXPECT_EQ(s.sites.size(), sparse.size());
  std::vector<Vec3> dense;
  for (int j = 0; j < 20; ++j)
    for (int i = 0; i < 20; ++i) dense.emplace_back(0.05 * i + 0.025, 0.05 * j + 0.025, 0);
  const PowerSites d = BinPowerSites(dense, 0.5);  // a 1 x 1 mm patch: 4 cells
  ASSERT_EQ(d.sites.size(), 4u);
  for (size_t i = 0; i < dense.size(); ++i) {
    const Vec3& site = dense[d.sites[d.site_of[i]]];
    EXPECT_EQ(std::floor(site.x() / 0.5), std::floor(dense[i].x() / 0.5));
    EXPECT_EQ(std::floor(site.y() / 0.5), std::floor(dense[i].y() / 0.5));
  }
}

// For the registration only, so a large set is compensated on every k-th centre: each comes
// back one ball radius from its centre, with its source line.
TEST(Outliers, SpikesAreFlaggedASmoothBumpIsNot) {
  std::mt19937_64 rng(5);
  std::normal_distribution<double> noise(0, 0.3);
  std::vector<Vec3> pos;
  std::vector<double> d;
  for (const Vec2& p : Raster(40)) {
    pos.emplace_back(p.x(), p.y(), 0);
    d.push_back(3.0 * std::exp(-(p - Vec2(5, 5)).squaredNorm() / 18.0) + noise(rng));
  }
  d[100] += 40;
  d[500] -= 30;
  const std::vector<uint8_t> o = LocalOutliers(pos, d, 5, 1);
  size_t count = 0;
  for (uint8_t v : o) count += v;
  EXPECT_EQ(count, 2u);
  EXPECT_TRUE(o[100]);
  EXPECT_TRUE(o[500]);
  // And the noise is measured as it was made, the bump cancelling in the local differences.
  EXPECT_NEAR(LocalNoise(pos, d, 8), 0.3, 0.03);
}

// The deviation rounds' second outlier pass keeps the first pass's neighbourhoods (a refit moves
// the points by micrometres): the same verdicts as a fresh search.
TEST(Outliers, KeptNeighbourhoodsGiveTheFreshSearchsAnswer) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> noise(0, 0.3);
  std::vector<Vec3> pos;
  std::vector<double> d;
  for (const Vec2& p : Raster(30)) {
    pos.emplace_back(p.x(), p.y(), 0);
    d.push_back(noise(rng));
  }
  d[77] += 25;
  OutlierNeighbourhoods kept;
  const std::vector<uint8_t> first = LocalOutliers(pos, d, 5, 1, &kept);
  ASSERT_EQ(kept.valid.size(), pos.size());
  ASSERT_EQ(kept.table->size(), pos.size() * 9);
  const auto table = kept.table;
  std::vector<Vec3> moved = pos;
  for (Vec3& p : moved) p += Vec3(1e-4, -2e-4, 3e-4);
  EXPECT_EQ(LocalOutliers(moved, d, 5, 1, &kept), first);
  EXPECT_EQ(LocalOutliers(moved, d, 5, 1), first);
  EXPECT_EQ(kept.table, table);  // the same table used again, not searched again
  // One point off the design: the neighbourhoods of all points serve still, the rings that held
  // it searched again among the points on the design (a scan always has points beyond the face's
  // edge): the verdicts of a fresh search among the points on the design, and with the search
  // over the same positions, the same rings.
  d[3] = std::numeric_limits<double>::quiet_NaN();
  const std::vector<uint8_t> fresh = LocalOutliers(pos, d, 5, 1);
  EXPECT_EQ(LocalOutliers(pos, d, 5, 1, &kept), fresh);
  EXPECT_EQ(kept.table, table);
  EXPECT_EQ(kept.valid.size(), pos.size());
  // A band of the points off the design (a face's edge across the measurement) and bumps at its
  // edge: the kept neighbourhoods of all points give the fresh search's verdicts still.
  std::vector<double> banded = d;
  std::mt19937_64 band_rng(11);
  std::normal_distribution<double> edge_bump(0, 1.5);
  for (size_t i = 0; i < pos.size(); ++i) {
    if (pos[i].x() > 0.6 * pos.back().x()) banded[i] = std::numeric_limits<double>::quiet_NaN();
    else if (pos[i].x() > 0.5 * pos.back().x()) banded[i] += edge_bump(band_rng);
  }
  const auto off = std::count_if(banded.begin(), banded.end(), [](double v) { return std::isnan(v); });
  ASSERT_GT(off, static_cast<long>(pos.size() / 10));
  ASSERT_LT(off, static_cast<long>(pos.size() / 2));
  OutlierNeighbourhoods all_points = kept;
  EXPECT_EQ(LocalOutliers(pos, banded, 5, 0.5, &all_points), LocalOutliers(pos, banded, 5, 0.5));
  EXPECT_EQ(all_points.table, table);
  // Neighbourhoods found among the points on the design (none kept before) serve LocalNoise over
  // the same points: the same figure.
  OutlierNeighbourhoods among;
  EXPECT_EQ(LocalOutliers(pos, d, 5, 1, &among), fresh);
  EXPECT_EQ(among.valid.size(), pos.size() - 1);
  std::vector<double> finite;
  std::vector<Vec3> on;
  for (size_t i = 0; i < pos.size(); ++i)
    if (std::isfinite(d[i])) finite.push_back(d[i]), on.push_back(pos[i]);
  EXPECT_EQ(LocalNoise(on, finite, 8, among.table.get()), LocalNoise(on, finite, 8));
  // The reader's neighbourhoods (rows of 11 here: a far-point k of 10) serve all points alike.
  d[3] = 0.1;
  const auto rows = std::make_shared<const std::vector<uint32_t>>(NeighborIndex(pos).NearestTable(11));
  OutlierNeighbourhoods all = NeighbourhoodsOfAll(rows, 11, pos.size());
  ASSERT_EQ(all.valid.size(), pos.size());
  EXPECT_EQ(LocalOutliers(pos, d, 5, 1, &all), LocalOutliers(pos, d, 5, 1));
  EXPECT_TRUE(NeighbourhoodsOfAll(rows, 8, pos.size()).valid.empty());  // rows too short: none
}

// A pass seeded with an earlier pass's foot points (a refit's pose, micrometres away) finds the
// foot points a fresh search finds.
TEST(DeviationAtPose, SeedsFromANearbyPassGiveTheFreshSearchsFeet) {
  const testing::SphereSurface sphere(88.33, 30.0);
  std::vector<Vec3> centres;
  for (const Vec2& p : Raster(50)) {
    const Vec2 xy = 0.5 * p;
    const double z = -xy.squaredNorm() / (88.33 + std::sqrt(88.33 * 88.33 - xy.squaredNorm()));
    centres.emplace_back(xy.x(), xy.y(), z + 1.0);
  }
  DeviationOptions o;
  o.probe_radius_mm = 1.0;
  const Rigid3d a = Rigid3d::FromAxisAngle(Vec3(1, 0, 0), 1e-3, Vec3(0.01, 0, 0));
  const Rigid3d b = Rigid3d::FromAxisAngle(Vec3(1, 0.2, 0).normalized(), 1.001e-3, Vec3(0.0101, 1e-4, 0));
  const DeviationField first = DeviationAtPose(sphere, centres, a, o);
  const DeviationField fresh = DeviationAtPose(sphere, centres, b, o);
  const std::vector<Vec2> seeds = SeedsOf(first.feet);
  const DeviationField seeded = DeviationAtPose(sphere, centres, b, o, &seeds);
  ASSERT_EQ(seeded.size(), fresh.size());
  for (size_t i = 0; i < fresh.size(); ++i) {
    EXPECT_NEAR(seeded.deviation_um[i], fresh.deviation_um[i], 1e-9) << i;
    EXPECT_LT((seeded.feet[i].uv - fresh.feet[i].uv).norm(), 1e-9) << i;
  }
}

// The noise of the used points (the rounds' points less outliers and a rim outside the judged
// area) through the rounds' neighbourhoods renumbered among them: the figure a fresh search of
// the used points gives, to the estimate's own scatter, and the noise as it was made.
TEST(Uncertainty, TheRoundsNeighbourhoodsAmongTheUsedPointsGiveTheirNoise) {
  std::mt19937_64 rng(9);
  std::normal_distribution<double> noise(0, 0.3);
  std::vector<Vec3> pos;
  std::vector<double> d;
  for (const Vec2& p : Raster(60)) {
    pos.emplace_back(p.x(), p.y(), 0);
    d.push_back(noise(rng));
  }
  OutlierNeighbourhoods all;
  LocalOutliers(pos, d, 5, 1, &all);
  std::vector<uint8_t> keep(pos.size());
  std::vector<Vec3> used;
  std::vector<double> used_d;
  for (size_t i = 0; i < pos.size(); ++i) {
    keep[i] = pos[i].head<2>().norm() < 25.0 && i % 97 != 5;  // a rim and scattered outliers out
    if (keep[i]) used.push_back(pos[i]), used_d.push_back(d[i]);
  }
  const double kept = LocalNoiseAmong(all, d, keep), fresh = LocalNoise(used, used_d, 8);
  EXPECT_NEAR(kept, fresh, 0.02 * fresh);
  EXPECT_NEAR(kept, 0.3, 0.03);
  // Rows renumbered among the kept points by hand give LocalNoise the same figure, to the bit.
  std::vector<uint32_t> at(pos.size(), kNoNeighbour), rows;
  for (uint32_t i = 0, next = 0; i < pos.size(); ++i)
    if (keep[i]) at[i] = next++;
  for (size_t i = 0; i < pos.size(); ++i)
    if (keep[i])
      for (size_t j = 0; j < 9; ++j) rows.push_back(at[all.valid[(*all.table)[i * 9 + j]]]);
  EXPECT_EQ(LocalNoise(used, used_d, 8, &rows), kept);
  EXPECT_TRUE(std::isnan(LocalNoiseAmong(OutlierNeighbourhoods{}, d, keep)));  // no table
  // A kept point the neighbourhoods do not hold (theirs an earlier pass's): NaN, not a figure
  // that silently leaves it out.
  OutlierNeighbourhoods fewer = all;
  fewer.valid.pop_back();
  fewer.table = std::make_shared<const std::vector<uint32_t>>(all.table->begin(),
                                                              all.table->end() - 9);
  std::vector<uint8_t> keep_last = keep;
  keep_last.back() = 1;
  EXPECT_TRUE(std::isnan(LocalNoiseAmong(fewer, d, keep_last)));
}

// Chauvenet's criterion raises the outlier rule's sigmas only where noise alone would pass them.
TEST(Outliers, TheSigmasGrowWithTheCountOnlyBeyondNoiseAlone) {
  EXPECT_EQ(OutlierSigmasFor(5, 2821), 5.0);
  EXPECT_EQ(OutlierSigmasFor(5, 800000), 5.0);
  EXPECT_NEAR(OutlierSigmasFor(5, 1000000), 5.026, 1e-3);
  EXPECT_NEAR(OutlierSigmasFor(5, 10000000), 5.451, 1e-3);
  EXPECT_NEAR(OutlierSigmasFor(3, 40253), 4.370, 1e-3);
  EXPECT_NEAR(std::erfc(OutlierSigmasFor(0, 10000000) / std::sqrt(2.0)) * 1e7, 0.5, 1e-9);
}

TEST(Uncertainty, AnRmsIsKnownBetterThanAPvAndItsNoiseBiasIsCovered) {
  // 2 800 points with 0.3 um noise on an RMS of 1 um: spread sqrt(4 * 0.91 * 0.09 + 2 * 0.0081)
  // / sqrt(2800) / 2 = 0.0055 um, bias sqrt(1.09) - 1 = 0.044 um.
  const double u = RmsUncertaintyUm(1.0, 0.3, 2800);
  EXPECT_NEAR(u, 2 * std::sqrt(4 * 0.91 * 0.09 + 2 * 0.0081) / std::sqrt(2800.0) / 2 +
                     std::sqrt(1.09) - 1, 1e-12);
  EXPECT_LT(u, 0.06);
  EXPECT_TRUE(std::isnan(RmsUncertaintyUm(1.0, NAN, 2800)));
  // Simulated: the measured RMS of a known form plus noise lies within U (k = 2, about 95 %) of
  // the true RMS in nearly every trial.
  std::mt19937_64 rng(9);
  std::normal_distribution<double> noise(0, 0.3);
  int within = 0;
  for (int trial = 0; trial < 100; ++trial) {
    double sum2 = 0, true2 = 0;
    for (int i = 0; i < 2800; ++i) {
      const double form = std::sin(i * 0.01) * std::sqrt(2.0);
      const double d = form + noise(rng);
      sum2 += d * d;
      true2 += form * form;
    }
    const double rms = std::sqrt(sum2 / 2800), true_rms = std::sqrt(true2 / 2800);
    within += std::abs(rms - true_rms) < RmsUncertaintyUm(rms, 0.3, 2800);
  }
  EXPECT_GE(within, 90);
}

}  // namespace
}  // namespace lensqc::metrology
