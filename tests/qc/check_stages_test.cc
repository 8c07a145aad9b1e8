// Each stage of the check alone, against a known answer: coverage of a disk, plausibility of a
// pose, statistics, form, power sites, outliers, noise, the verdict's criteria and gates.
#include "qc/check/check_stages.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "common/analytic_surfaces.h"
#include "core/power.h"

namespace lensqc::qc {
namespace {

// A 1 mm raster inside a disk of `diameter_mm` about `centre`, optionally only where keep(x, y).
template <typename Keep>
std::vector<Vec2> Raster(double diameter_mm, Vec2 centre, Keep keep, double step_mm = 1.0) {
  std::vector<Vec2> xy;
  const int n = static_cast<int>(std::floor(0.5 * diameter_mm / step_mm));
  for (int j = -n; j <= n; ++j)
    for (int i = -n; i <= n; ++i) {
      const Vec2 p(i * step_mm, j * step_mm);
      if (p.norm() <= 0.5 * diameter_mm && keep(p.x(), p.y())) xy.push_back(centre + p);
    }
  return xy;
}
std::vector<Vec2> Raster(double diameter_mm) {
  return Raster(diameter_mm, Vec2::Zero(), [](double, double) { return true; });
}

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
TEST(ProbeCompensation, ALargeSetIsThinnedForTheRegistration) {
  PointSet centres;
  for (int i = 0; i < 60; ++i)
    for (int j = 0; j < 50; ++j) {
      centres.points.emplace_back(i * 0.5, j * 0.5, 0.002 * (i * i + j * j));
      centres.source_lines.push_back(long(centres.points.size()) + 1);
    }
  const PointSet all = CompensateWithJetNormals(centres, 1.0, 25, 0);
  EXPECT_EQ(all.size(), centres.size());
  const PointSet thinned = CompensateWithJetNormals(centres, 1.0, 25, 1000);
  ASSERT_EQ(thinned.size(), 1000u);  // every 3rd of 3 000
  ASSERT_EQ(thinned.source_lines.size(), thinned.size());
  for (size_t k = 0; k < thinned.size(); ++k) {
    EXPECT_EQ(thinned.source_lines[k], centres.source_lines[3 * k]);
    EXPECT_NEAR((thinned.points[k] - centres.points[3 * k]).norm(), 1.0, 1e-9);
  }
}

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

TEST(Plausibility, TheDesignOriginMustSitNearTheMeasuredCentre) {
  DeviationField f;
  for (const Vec2& p : Raster(60, Vec2(2, 0), [](double, double) { return true; })) {
    f.surface_design.emplace_back(p.x(), p.y(), 0);
    f.deviation_um.push_back(0);
  }
  f.is_outlier.assign(f.size(), 0);
  f.in_aperture.assign(f.size(), 1);
  Plausibility p = CheckPlausibility(f, 60);
  EXPECT_TRUE(p.plausible) << p.reason;
  EXPECT_NEAR(p.origin_offset_mm, 2.0, 1e-9);
  EXPECT_NEAR(p.origin_limit_mm, 7.5, 1e-12);
  for (Vec3& q : f.surface_design) q.x() += 8;  // 10 mm off: more than a quarter of 30 mm
  p = CheckPlausibility(f, 60);
  EXPECT_FALSE(p.plausible);
  EXPECT_NE(p.reason.find("design origin lies 10 mm"), std::string::npos) << p.reason;
  // A fit that leaves 6 % of the points off the design cannot be a lens on a machine.
  for (Vec3& q : f.surface_design) q.x() -= 8;
  for (size_t i = 0; i < f.size() * 6 / 100; ++i) f.deviation_um[i] = NAN;
  p = CheckPlausibility(f, 60);
  EXPECT_FALSE(p.plausible);
  EXPECT_NE(p.reason.find("off the design"), std::string::npos) << p.reason;
}

TEST(MachinePlacement, DecentrationTiltAndTwistOfAKnownPose) {
  const Rigid3d measurement_from_design =
      Rigid3d::FromAxisAngle(Vec3::UnitZ(), 30 * M_PI / 180, Vec3(1, -2, 3));
  const LensPlacement p = MachinePlacement(measurement_from_design.Inverse());
  EXPECT_NEAR(p.decentration_mm.x(), 1, 1e-12);
  EXPECT_NEAR(p.decentration_mm.y(), -2, 1e-12);
  EXPECT_NEAR(p.tilt_arcmin, 0, 1e-6);
  EXPECT_NEAR(p.rotation_about_axis_deg, 30, 1e-9);
}

CheckResult Judged(const Tolerances& t, size_t points, size_t sites) {
  CheckResult r;
  r.deviation.count = points;
  r.deviation.pv_um = 4;
  r.deviation.rms_um = 1;
  r.power.count = sites;
  r.power.mean_sphere_p95_abs_dpt = 0.05;
  r.power.cylinder_p95_abs_dpt = 0.05;
  r.uncertainty_um = 0.5;
  r.rms_uncertainty_um = 0.05;
  r.power_uncertainty_dpt = 0.02;
  r.coverage.sufficient = true;
  r.registration.converged = true;
  r.criteria = JudgeTolerances(t, r);
  return r;
}

TEST(Verdict, AllCriteriaMetPasses) {
  CheckResult r = Judged(Tolerances{}, 2800, 2800);
  ASSERT_EQ(r.criteria.size(), 4u);
  DecideVerdict(VerdictGates(r, Plausibility{}), r);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
}

TEST(Verdict, NoCriterionEnabledIsNeverAPass) {
  Tolerances off{kUnset, kUnset, kUnset, kUnset};
  CheckResult r = Judged(off, 2800, 2800);
  EXPECT_TRUE(r.criteria.empty());
  DecideVerdict(VerdictGates(r, Plausibility{}), r);
  EXPECT_EQ(r.verdict, Verdict::kIndeterminate);
  EXPECT_NE(r.reason.find("no criterion enabled"), std::string::npos);
}

TEST(Verdict, TooFewSitesOrPointsCannotPass) {
  CheckResult r = Judged(Tolerances{}, kMinFormPoints - 1, 0);
  for (const Criterion& c : r.criteria) EXPECT_EQ(c.verdict, Verdict::kIndeterminate) << c.name;
  DecideVerdict(VerdictGates(r, Plausibility{}), r);
  EXPECT_EQ(r.verdict, Verdict::kIndeterminate);
  EXPECT_NE(r.reason.find("needs at least 20"), std::string::npos) << r.reason;
  // A power noise that could not be estimated (NaN) is not a zero guard band.
  CheckResult n = Judged(Tolerances{}, 2800, 2800);
  n.power_uncertainty_dpt = kUnset;
  n.criteria = JudgeTolerances(Tolerances{}, n);
  EXPECT_EQ(n.criteria[2].verdict, Verdict::kIndeterminate);
}

TEST(Verdict, CoveragePlausibilityAndConvergenceGateAPassAndAFail) {
  CheckResult r = Judged(Tolerances{}, 2800, 2800);
  r.coverage.fraction = 0.12;
  r.coverage.aperture_mm = 60;
  r.coverage.aperture_source = "the aperture option";
  r.coverage.sufficient = false;
  DecideVerdict(VerdictGates(r, Plausibility{}), r);
  EXPECT_EQ(r.verdict, Verdict::kIndeterminate);
  EXPECT_NE(r.reason.find("cover 12 % of the 60 mm clear aperture"), std::string::npos) << r.reason;

  CheckResult bad = Judged(Tolerances{1, 2, 0.25, 0.25}, 2800, 2800);  // PV 4 > 1 + 0.5: fails
  Plausibility off;
  off.plausible = false;
  off.reason = "the design origin lies 20 mm from the centre";
  DecideVerdict(VerdictGates(bad, off), bad);
  EXPECT_EQ(bad.verdict, Verdict::kIndeterminate);  // a fail at an implausible pose is no verdict
  EXPECT_NE(bad.reason.find("implausible registration"), std::string::npos);

  CheckResult nc = Judged(Tolerances{}, 2800, 2800);
  nc.registration.converged = false;
  nc.registration.termination = "final least-squares fit did not converge: 50 steps";
  DecideVerdict(VerdictGates(nc, Plausibility{}), nc);
  EXPECT_EQ(nc.verdict, Verdict::kIndeterminate);
  EXPECT_NE(nc.reason.find("did not converge: 50 steps"), std::string::npos);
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

// The verdict's text and back (result.json, the history and the index read it back).
TEST(Criteria, VerdictTextRoundTripsAndAnythingElseIsAnError) {
  for (Verdict v : {Verdict::kPass, Verdict::kFail, Verdict::kIndeterminate, Verdict::kError})
    EXPECT_EQ(VerdictFromString(ToString(v)), v);
  EXPECT_EQ(VerdictFromString("PASS"), Verdict::kError);
  EXPECT_EQ(VerdictFromString(""), Verdict::kError);
}

TEST(Criteria, TheDecisionRuleAtItsBoundaries) {
  EXPECT_EQ(Judge("x", 9.0, 10, 1, 1, 1).verdict, Verdict::kPass);   // = L - U
  EXPECT_EQ(Judge("x", 9.5, 10, 1, 1, 1).verdict, Verdict::kIndeterminate);
  EXPECT_EQ(Judge("x", 11.0, 10, 1, 1, 1).verdict, Verdict::kIndeterminate);  // = L + U
  EXPECT_EQ(Judge("x", 11.01, 10, 1, 1, 1).verdict, Verdict::kFail);
  EXPECT_EQ(Judge("x", NAN, 10, 1, 1, 1).verdict, Verdict::kIndeterminate);
  EXPECT_EQ(CombineCriteria({}), Verdict::kIndeterminate);
}

TEST(Inputs, TheDesignApertureIsTheInscribedCircleAboutItsOrigin) {
  nurbs::Design d;
  nurbs::FaceInfo f;
  f.bounds.min = Vec3(-36, -35, -5);
  f.bounds.max = Vec3(36, 37, 0);
  d.faces = {f};
  EXPECT_DOUBLE_EQ(DesignApertureMm(d), 70.0);
  d.faces[0].bounds.min.x() = 1;  // origin outside
  EXPECT_DOUBLE_EQ(DesignApertureMm(d), 0.0);
}

TEST(ResolvePointFileOptions, AnOptionWinsThenTheFileThenTheDefault) {
  metrology::PointFileSettings declared;
  declared.probe_radius_mm = 1.0;
  declared.refractive_index = 1.6;
  CheckOptions given;  // both auto
  ResolvedOptions r = ResolvePointFileOptions(given, declared, "m.xyz");
  EXPECT_EQ(r.options.probe_radius_mm, 1.0);
  EXPECT_EQ(r.options.refractive_index, 1.6);
  EXPECT_EQ(r.probe_radius_source, "m.xyz's probe_radius_mm comment");
  EXPECT_EQ(r.refractive_index_source, "m.xyz's refractive_index comment");
  r = ResolvePointFileOptions(given, {}, "m.xyz");
  EXPECT_EQ(r.options.probe_radius_mm, 0.0);
  EXPECT_EQ(r.options.refractive_index, kDefaultIndex);
  EXPECT_EQ(r.probe_radius_source, "the default");
  given.probe_radius_mm = 0.0;  // an explicit 0 (surface points) is not auto
  given.refractive_index = 1.5;
  r = ResolvePointFileOptions(given, declared, "m.xyz");
  EXPECT_EQ(r.options.probe_radius_mm, 0.0);
  EXPECT_EQ(r.options.refractive_index, 1.5);
  EXPECT_EQ(r.probe_radius_source, "the option");
}

TEST(DefaultLensId, TheStemUnlessItIsGenericThenTheFolder) {
  EXPECT_EQ(DefaultLensId("/data/job7/L-0042.xyz"), "L-0042");
  EXPECT_EQ(DefaultLensId("/data/job7/measured.xyz"), "job7");
  EXPECT_EQ(DefaultLensId("/data/L-0042/Scan.ply"), "L-0042");
  EXPECT_EQ(DefaultLensId("/data/L-0042/points.csv"), "L-0042");
}

}  // namespace
}  // namespace lensqc::qc
