// Each stage of the check alone, against a known answer: probe compensation, plausibility of a
// pose, the machine placement, the verdict's criteria and gates, inputs (the metrology stages:
// tests/metrology/deviation_field_test.cc).
#include "qc/check/check_stages.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "common/analytic_surfaces.h"
#include "common/raster.h"
#include "core/power.h"

namespace lensqc::qc {
namespace {

using testing::Raster;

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
  r.power.stats.count = sites;
  r.power.stats.mean_sphere.p95_abs_dpt = 0.05;
  r.power.stats.cylinder.p95_abs_dpt = 0.05;
  r.uncertainty.pv_um = 0.5;
  r.uncertainty.rms_um = 0.05;
  r.uncertainty.power_dpt = 0.02;
  r.coverage.sufficient = true;
  r.registration.converged = true;
  r.criteria = JudgeTolerances(t, r.deviation, r.power.stats, r.uncertainty);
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
  n.uncertainty.power_dpt = kUnset;
  n.criteria = JudgeTolerances(Tolerances{}, n.deviation, n.power.stats, n.uncertainty);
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
