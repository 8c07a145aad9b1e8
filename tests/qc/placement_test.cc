// Placement against a fixture with known answers: synthetic lenses made with a known E
// (made = E * design) under a known fixture, measured, fitted by the exact refinement, and
// reported in lens terms. Also the fixture reader, the ANSI axis table, the verdicts on both sides
// of each limit, the undetermined figures of symmetric designs, the probe-radius diagnostic and
// the report panel.
#include "qc/lens/placement.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <iostream>
#include <limits>
#include <nlohmann/json.hpp>

#include "common/analytic_surfaces.h"
#include "core/errors.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/sample_designs.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

constexpr double kDeg = M_PI / 180.0;

Rigid3d Fixture() {
  return Rigid3d::FromAxisAngle(Vec3(0.2, -0.3, 1.0), 12 * kDeg, Vec3(3.0, -2.0, 40.0));
}

// E = translation t after a twist alpha about z and a tilt -beta about y, both through the
// design origin. Known answers at the PRP (0, 0) for a surface with its apex there and normal +z:
// axis error alpha; the made apex is at t, so with t = (0, 0, tz) thickness error tz; the made
// normal at the apex is R z, at beta from the design's: prism 100 (n - 1) tan(beta), its base
// towards +x turned by alpha (tilting by -beta about y raises the +x side: more material there).
Rigid3d MadeFromDesign(double alpha_deg, double beta_deg, const Vec3& t) {
  const Eigen::Quaterniond q = Eigen::Quaterniond(Eigen::AngleAxisd(alpha_deg * kDeg, Vec3::UnitZ())) *
                               Eigen::Quaterniond(Eigen::AngleAxisd(-beta_deg * kDeg, Vec3::UnitY()));
  return Rigid3d(q, t);
}

// The check's fit of a lens made with E, measured on the fixture, with noise (um).
registration::ExactRefinementResult Fit(const ExactSurface& design, const Rigid3d& e,
                                        double noise_um, uint64_t seed = 3) {
  const auto points = testing::SampleMeasurement(design, Fixture().Inverse() * e, noise_um, seed);
  // Started at the fixture (E = identity): as a check would after a good initial guess.
  registration::ExactRefinementOptions o;
  o.robust_kernel = registration::RobustKernel::kNone;
  const auto r = registration::RefineExact(design, points, Fixture(), o);
  EXPECT_TRUE(r.converged) << r.message;
  return r;
}

Placement PlacementOf(const ExactSurface& design, const Rigid3d& e, double noise_um = 0.3,
                      PlacementOptions options = {}) {
  return ComputePlacement(design, FitOf(Fit(design, e, noise_um)), Fixture(), options);
}

// The figures against their truths, for the record of a run.
void Print(const char* what, const Placement& p, double axis, double prism, double thickness,
           const Vec2& decentration) {
  std::cout << what << ": axis " << p.axis_error_deg.value - axis << " deg, prism "
            << p.prism_dpt.value - prism << ", thickness "
            << (p.thickness_error_mm.value - thickness) * 1e3 << " um, decentration ("
            << (p.decentration_x_mm.determined
                    ? std::to_string((p.decentration_x_mm.value - decentration.x()) * 1e3)
                    : std::string("undetermined"))
            << ", "
            << (p.decentration_y_mm.determined
                    ? std::to_string((p.decentration_y_mm.value - decentration.y()) * 1e3)
                    : std::string("undetermined"))
            << ") um off the truth\n";
}

const Criterion* Find(const Placement& p, const std::string& name) {
  for (const Criterion& c : p.criteria)
    if (c.name == name) return &c;
  return nullptr;
}

// A concave toric back surface measured from +z (the lens lies on its front): the toric's height
// negated, z = +sag, so the material is below (-z) as for a front surface.
class ConcaveToric : public testing::HeightFieldSurface {
 public:
  ConcaveToric() : HeightFieldSurface(33.0), toric_(110.0, 85.0, 33.0) {}
  std::string Describe() const override { return "concave toric back surface"; }
  testing::HeightJet Jet(double x, double y) const override {
    testing::HeightJet j = toric_.Jet(x, y);
    return {-j.h, -j.hx, -j.hy, -j.hxx, -j.hxy, -j.hyy};
  }

 private:
  testing::ToricSurface toric_;
};

TEST(Placement, EIsTheFixtureTimesTheInverseFit) {
  // made = E * design under the fixture: machine points p = F^-1 E s; the fit D maps them back
  // onto the design, D p = s, so D = E^-1 F and E = F D^-1.
  const auto design = testing::TestFreeform();
  const Rigid3d e = MadeFromDesign(2.0, 0.4, Vec3(0.3, -0.2, 0.05));
  const auto r = Fit(design, e, 0.0);
  EXPECT_TRUE(testing::PosesNear(r.design_from_measurement, e.Inverse() * Fixture(), 0.01, 0.1));
  const Placement p = ComputePlacement(design, FitOf(r), Fixture(), {});
  EXPECT_TRUE(testing::PosesNear(p.made_from_design, e, 0.01, 0.1));
}

TEST(Placement, ToricFrontWithKnownAxisPrismAndThickness) {
  const auto design = testing::TestToric();  // Rx 100, Ry 80: 1.25 D of cylinder at n = 1.5
  const double beta = std::atan(0.25 / 50.0) / kDeg;  // 0.25 prism dioptres at n = 1.5
  const Placement p = PlacementOf(design, MadeFromDesign(4.0, beta, Vec3(0, 0, 0.12)));
  Print("toric front", p, 4.0, 0.25, 0.12, Vec2::Zero());
  EXPECT_NEAR(p.axis_error_deg.value, 4.0, 0.05);
  EXPECT_TRUE(p.axis_error_deg.determined);
  EXPECT_GT(p.axis_error_deg.u, 0.0);
  EXPECT_LT(p.axis_error_deg.u, 0.02);
  EXPECT_NEAR(p.prism_dpt.value, 0.25, 0.02);
  EXPECT_NEAR(p.prism_base_deg.value, 4.0, 1.0);
  EXPECT_NEAR(p.tilt_arcmin.value, beta * 60, 0.02 / 50 / kDeg * 60);
  EXPECT_NEAR(p.thickness_error_mm.value, 0.12, 0.003);
  EXPECT_NEAR(p.design_cylinder_dpt, 1.25, 1e-6);
  EXPECT_NEAR(p.design_axis_deg, 0.0, 1e-6);  // the weaker meridian (R 100) is along x
  // The torus is a surface of revolution about an axis parallel to y: sliding along x (with the
  // matching tilt) leaves it unchanged, so x decentration is undetermined; and with the made
  // lens turned by 4 degrees that slide has a design-y component too (see the next test).
  EXPECT_FALSE(p.decentration_x_mm.determined);
  EXPECT_FALSE(p.decentration_y_mm.determined);
  EXPECT_TRUE(p.prism_dpt.determined);
  EXPECT_TRUE(p.thickness_error_mm.determined);
  // 1.25 D of cylinder: ANSI limit 3 degrees, so a 4 degree error fails.
  const Criterion* axis = Find(p, "axis_deg");
  ASSERT_NE(axis, nullptr);
  EXPECT_DOUBLE_EQ(axis->limit, 3.0);
  EXPECT_EQ(axis->verdict, Verdict::kFail);
  EXPECT_EQ(Find(p, "prism_dpt")->verdict, Verdict::kPass);
  EXPECT_EQ(Find(p, "thickness_mm")->verdict, Verdict::kPass);
  // The slide is a symmetry of the torus: the decentration judged is the one across it.
  const Criterion* dec = Find(p, "decentration_mm");
  ASSERT_NE(dec, nullptr);
  EXPECT_TRUE(p.decentration_across_symmetry);
  EXPECT_EQ(dec->verdict, Verdict::kPass) << Describe(*dec);
}

TEST(Placement, ToricDecentrationAcrossItsSweepIsDetermined) {
  const auto design = testing::TestToric();
  const Placement p = PlacementOf(design, MadeFromDesign(0, 0, Vec3(0, 0.35, 0)));
  // The torus slides along itself in x (its weaker meridian): that component is not applicable
  // to it, and the decentration judged is the one across the slide.
  EXPECT_FALSE(p.decentration_x_mm.determined);
  EXPECT_FALSE(p.decentration_x_mm.applicable);
  EXPECT_TRUE(p.decentration_y_mm.determined);
  EXPECT_NEAR(p.decentration_y_mm.value, 0.35, 0.02);
  EXPECT_GT(p.decentration_y_mm.u, 0.0);
  EXPECT_TRUE(p.decentration_across_symmetry);
  EXPECT_TRUE(p.decentration_mm.determined);
  EXPECT_NEAR(p.decentration_mm.value, 0.35, 0.02);
  const Criterion* c = Find(p, "decentration_mm");
  ASSERT_NE(c, nullptr);
  EXPECT_EQ(c->verdict, Verdict::kPass);
}

TEST(Placement, ToricTurnedByAHalfTurnReadsItsAxisAsACylinderAxis) {
  // A toric is its own image under a half turn about z: a lens made 0.5 deg off and held turned
  // by 180 deg is the lens made 0.5 deg off.
  const auto design = testing::TestToric();
  const Placement p = PlacementOf(design, MadeFromDesign(180.5, 0, Vec3::Zero()));
  EXPECT_TRUE(p.half_turn_symmetric);
  EXPECT_NEAR(p.axis_error_deg.value, 0.5, 0.05);
  const Criterion* axis = Find(p, "axis_deg");
  ASSERT_NE(axis, nullptr);
  EXPECT_EQ(axis->verdict, Verdict::kPass);
  // A freeform without that symmetry keeps the whole circle (fitted from its true pose: the
  // refinement alone does not turn 170 degrees).
  const auto freeform = testing::TestFreeform();
  const Rigid3d e = MadeFromDesign(170.0, 0, Vec3::Zero());
  const auto points = testing::SampleMeasurement(freeform, Fixture().Inverse() * e, 0.3, 3);
  registration::ExactRefinementOptions o;
  o.robust_kernel = registration::RobustKernel::kNone;
  const auto fit = registration::RefineExact(freeform, points, e.Inverse() * Fixture(), o);
  const Placement f = ComputePlacement(freeform, FitOf(fit), Fixture(), {});
  EXPECT_FALSE(f.half_turn_symmetric);
  EXPECT_NEAR(f.axis_error_deg.value, 170.0, 0.05);
}

TEST(Placement, ConcaveToricBackSurface) {
  // Back surface up, front on the block: a made surface higher along +z is further from the
  // front, a thicker lens; raised at +x (tilt -beta about y) the lens is thicker at +x, base 0.
  const ConcaveToric design;
  const double beta = std::atan(0.2 / 50.0) / kDeg;
  const Placement p = PlacementOf(design, MadeFromDesign(-2.5, beta, Vec3(0, 0, 0.08)));
  Print("concave toric back", p, -2.5, 0.2, 0.08, Vec2::Zero());
  EXPECT_NEAR(p.axis_error_deg.value, -2.5, 0.05);
  EXPECT_NEAR(p.thickness_error_mm.value, 0.08, 0.003);
  EXPECT_NEAR(p.prism_dpt.value, 0.2, 0.02);
  EXPECT_NEAR(p.prism_base_deg.value, 360.0 - 2.5, 1.0);
  EXPECT_GT(p.design_cylinder_dpt, 0.5);
  // Thinner instead: the made back surface lower along z.
  const Placement thinner = PlacementOf(design, MadeFromDesign(0, 0, Vec3(0, 0, -0.05)));
  EXPECT_NEAR(thinner.thickness_error_mm.value, -0.05, 0.003);
}

TEST(Placement, ConvexFrontThickerAndThinner) {
  const auto design = testing::TestFreeform();
  EXPECT_NEAR(PlacementOf(design, MadeFromDesign(0, 0, Vec3(0, 0, 0.1))).thickness_error_mm.value,
              0.1, 0.003);
  EXPECT_NEAR(PlacementOf(design, MadeFromDesign(0, 0, Vec3(0, 0, -0.1))).thickness_error_mm.value,
              -0.1, 0.003);
  const double beta = std::atan(0.3 / 50.0);
  const Placement up_y = PlacementOf(
      design, Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(-beta, Vec3::UnitX())), Vec3::Zero()));
  // -beta about x maps +y to (0, cos, -sin): lowers +y, so the thicker edge is -y: base 270.
  EXPECT_NEAR(up_y.prism_base_deg.value, 270.0, 1.0);
  EXPECT_NEAR(up_y.prism_dpt.value, 0.3, 0.02);
}

TEST(Placement, ProgressiveWithKnownDecentration) {
  nurbs::SampleDesignSpec spec;
  spec.kind = nurbs::SampleDesignKind::kProgressive;
  const auto design = nurbs::MakeSampleDesign(spec);
  // Decentred by (0.4, -0.3) mm with a 1.5 degree twist; the PRP at the design origin.
  const Rigid3d e = Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(1.5 * kDeg, Vec3::UnitZ())),
                            Vec3(0.4, -0.3, 0.0));
  const Placement p = PlacementOf(*design, e);
  EXPECT_NEAR(p.axis_error_deg.value, 1.5, 0.05);
  EXPECT_TRUE(p.decentration_x_mm.determined);
  EXPECT_TRUE(p.decentration_y_mm.determined);
  EXPECT_NEAR(p.decentration_x_mm.value, 0.4, 0.02);
  EXPECT_NEAR(p.decentration_y_mm.value, -0.3, 0.02);
  EXPECT_NEAR(p.decentration_mm.value, 0.5, 0.02);
  // Known thickness: the made surface above the origin is the design at R^-1 (-t): z there.
  const Vec3 back = e.rotation.inverse() * Vec3(-0.4, 0.3, 0);
  const double z_expected =
      nurbs::SampleDesignZ(spec, back.x(), back.y()) - nurbs::SampleDesignZ(spec, 0, 0);
  Print("progressive", p, 1.5, p.prism_dpt.value, z_expected, Vec2(0.4, -0.3));
  EXPECT_NEAR(p.thickness_error_mm.value, z_expected, 0.003);
  EXPECT_EQ(Find(p, "decentration_mm")->verdict, Verdict::kPass);
  // The prism of a pure decentration (Prentice): the design slope at the shifted point.
  EXPECT_TRUE(p.prism_dpt.determined);
  EXPECT_LT(p.prism_dpt.u, 0.005);
}

TEST(Placement, SphereDecentrationAndAsphereAxisAreNotApplicable) {
  const auto sphere = testing::TestSphere();
  PlacementOptions fixed_axis;
  fixed_axis.axis_limit_deg = 3.0;
  const Placement s = PlacementOf(sphere, MadeFromDesign(0, 0, Vec3(0, 0, 0.05)), 0.3, fixed_axis);
  EXPECT_FALSE(s.decentration_mm.determined);
  EXPECT_FALSE(s.decentration_mm.applicable);
  EXPECT_FALSE(s.axis_error_deg.determined);
  EXPECT_FALSE(s.axis_error_deg.applicable);
  EXPECT_TRUE(std::isnan(s.decentration_mm.u));
  EXPECT_TRUE(s.thickness_error_mm.determined);  // the same sphere, wherever it slid
  EXPECT_TRUE(s.prism_dpt.determined);
  EXPECT_TRUE(s.prism_dpt.applicable);
  EXPECT_NEAR(s.thickness_error_mm.value, 0.05, 0.003);
  EXPECT_NEAR(s.prism_dpt.value, 0.0, 0.02);
  // Not applicable: no criterion (a note says so), so the sphere's verdict rests on what applies.
  EXPECT_EQ(Find(s, "decentration_mm"), nullptr);
  EXPECT_EQ(Find(s, "axis_deg"), nullptr);
  ASSERT_NE(Find(s, "prism_dpt"), nullptr);
  EXPECT_EQ(Find(s, "prism_dpt")->verdict, Verdict::kPass);
  EXPECT_EQ(Find(s, "thickness_mm")->verdict, Verdict::kPass);
  int notes = 0;
  for (const std::string& n : s.notes) notes += n.find("not applicable") != std::string::npos;
  EXPECT_EQ(notes, 2);

  // A sphere made with prism: the made sphere's centre is determined, and so is its prism.
  const double beta = std::atan(0.25 / 50.0) / kDeg;
  const Placement w = PlacementOf(sphere, MadeFromDesign(0, beta, Vec3(0.4, 0, 0)), 0.3);
  ASSERT_NE(Find(w, "prism_dpt"), nullptr);
  EXPECT_TRUE(w.prism_dpt.determined);
  std::cout << "sphere with prism: " << w.prism_dpt.value << " +- " << w.prism_dpt.u << "\n";

  const auto asphere = testing::TestAsphere();
  const Placement a = PlacementOf(asphere, MadeFromDesign(0, 0, Vec3(0.2, 0.1, 0)));
  EXPECT_FALSE(a.axis_error_deg.determined);
  EXPECT_FALSE(a.axis_error_deg.applicable);
  EXPECT_TRUE(a.decentration_mm.determined);
  EXPECT_NEAR(a.decentration_x_mm.value, 0.2, 0.02);
  EXPECT_NEAR(a.decentration_y_mm.value, 0.1, 0.02);
  // No cylinder: no axis criterion, and a note says why.
  EXPECT_EQ(Find(a, "axis_deg"), nullptr);
  ASSERT_FALSE(a.notes.empty());
  EXPECT_NE(a.notes[0].find("below 0.12 D"), std::string::npos) << a.notes[0];
}

TEST(Placement, VerdictsOnBothSidesOfEachLimit) {
  const auto toric = testing::TestToric();      // 1.25 D: axis limit 3 degrees
  const auto freeform = testing::TestFreeform();  // everything determined
  auto verdict = [](const Placement& p, const char* name) { return Find(p, name)->verdict; };
  EXPECT_EQ(verdict(PlacementOf(toric, MadeFromDesign(2.9, 0, Vec3::Zero())), "axis_deg"),
            Verdict::kPass);
  EXPECT_EQ(verdict(PlacementOf(toric, MadeFromDesign(-3.1, 0, Vec3::Zero())), "axis_deg"),
            Verdict::kFail);
  const double tan_pass = 0.31 / 50, tan_fail = 0.35 / 50;
  EXPECT_EQ(verdict(PlacementOf(freeform, MadeFromDesign(0, std::atan(tan_pass) / kDeg, Vec3::Zero())),
                    "prism_dpt"),
            Verdict::kPass);
  EXPECT_EQ(verdict(PlacementOf(freeform, MadeFromDesign(0, std::atan(tan_fail) / kDeg, Vec3::Zero())),
                    "prism_dpt"),
            Verdict::kFail);
  EXPECT_EQ(verdict(PlacementOf(freeform, MadeFromDesign(0, 0, Vec3(0.6, 0.7, 0))),
                    "decentration_mm"),
            Verdict::kPass);  // 0.92 mm
  EXPECT_EQ(verdict(PlacementOf(freeform, MadeFromDesign(0, 0, Vec3(0.7, 0.75, 0))),
                    "decentration_mm"),
            Verdict::kFail);  // 1.03 mm
  EXPECT_EQ(verdict(PlacementOf(freeform, MadeFromDesign(0, 0, Vec3(0, 0, 0.29))), "thickness_mm"),
            Verdict::kPass);
  EXPECT_EQ(verdict(PlacementOf(freeform, MadeFromDesign(0, 0, Vec3(0, 0, -0.31))), "thickness_mm"),
            Verdict::kFail);
  // A value within U of its limit is indeterminate: a tight guard band by a large coverage factor.
  PlacementOptions wide;
  wide.coverage_factor = 1e4;
  EXPECT_EQ(verdict(PlacementOf(freeform, MadeFromDesign(0, 0, Vec3(0, 0, 0.29)), 0.3, wide),
                    "thickness_mm"),
            Verdict::kIndeterminate);
  // Limits are options; NaN turns one off.
  PlacementOptions custom;
  custom.thickness_limit_mm = 0.1;
  custom.prism_limit_dpt = std::numeric_limits<double>::quiet_NaN();
  custom.axis_limit_deg = std::numeric_limits<double>::quiet_NaN();
  const Placement c = PlacementOf(toric, MadeFromDesign(5, 0, Vec3(0, 0, 0.15)), 0.3, custom);
  EXPECT_EQ(verdict(c, "thickness_mm"), Verdict::kFail);
  EXPECT_EQ(Find(c, "prism_dpt"), nullptr);
  EXPECT_EQ(Find(c, "axis_deg"), nullptr);
}

TEST(Placement, PrpOffTheOriginAndInvalidOptions) {
  const auto design = testing::TestFreeform();
  PlacementOptions o;
  o.prp_mm = Vec2(2.0, -4.0);
  // A pure raise along z raises the made surface everywhere by the same amount.
  const Placement p = PlacementOf(design, MadeFromDesign(0, 0, Vec3(0, 0, 0.07)), 0.3, o);
  EXPECT_NEAR(p.thickness_error_mm.value, 0.07, 0.003);
  EXPECT_NEAR(p.prism_dpt.value, 0.0, 0.02);
  o.prp_mm = Vec2(80, 0);
  EXPECT_THROW(PlacementOf(design, Rigid3d(), 0.3, o), InvalidInputError);
  o.prp_mm = Vec2::Zero();
  o.refractive_index = 0.9;
  EXPECT_THROW(PlacementOf(design, Rigid3d(), 0.3, o), InvalidInputError);
  o.refractive_index = 1.5;
  o.decentration_limit_mm = -1;
  EXPECT_THROW(PlacementOf(design, Rigid3d(), 0.3, o), InvalidInputError);
  // A fixture 10 m off (issue 27): the message names the fixture, not --prp-mm, never given.
  const auto r = Fit(design, Rigid3d(), 0.3);
  const Rigid3d far = Rigid3d(Eigen::Quaterniond::Identity(), Vec3(1e4, 0, 0)) * Fixture();
  try {
    ComputePlacement(design, FitOf(r), far, {});
    ADD_FAILURE() << "no error";
  } catch (const InvalidInputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("--fixture:", 0), 0u) << e.what();
  }
}

TEST(Placement, UncertaintyMatchesTheScatterOverNoiseDraws) {
  // Over noise draws the scatter of the axis error and of the thickness error matches u.
  const auto design = testing::TestToric();
  const Rigid3d e = MadeFromDesign(1.0, 0.1, Vec3(0, 0.1, 0.05));
  const int draws = 16;
  std::vector<double> axis, thick;
  double u_axis = 0, u_thick = 0;
  for (int k = 0; k < draws; ++k) {
    const Placement p = ComputePlacement(design, FitOf(Fit(design, e, 2.0, 50 + k)), Fixture(), {});
    axis.push_back(p.axis_error_deg.value);
    thick.push_back(p.thickness_error_mm.value);
    u_axis += p.axis_error_deg.u / draws;
    u_thick += p.thickness_error_mm.u / draws;
  }
  auto sd = [](const std::vector<double>& v) {
    double mean = 0, sq = 0;
    for (double x : v) mean += x / double(v.size());
    for (double x : v) sq += (x - mean) * (x - mean);
    return std::sqrt(sq / double(v.size() - 1));
  };
  std::cout << "axis sd " << sd(axis) << " deg, u " << u_axis << "; thickness sd " << sd(thick)
            << " mm, u " << u_thick << "\n";
  // 16 draws: the empirical standard deviation is good to about +-35 % (2 sigma).
  EXPECT_GT(sd(axis), 0.55 * u_axis);
  EXPECT_LT(sd(axis), 1.6 * u_axis);
  EXPECT_GT(sd(thick), 0.55 * u_thick);
  EXPECT_LT(sd(thick), 1.6 * u_thick);
}

TEST(Placement, JsonHasEveryFigureWithItsUncertaintyAndFlag) {
  const auto design = testing::TestToric();
  const Placement p = PlacementOf(design, MadeFromDesign(4.0, 0.2, Vec3(0, 0, 0.1)));
  const nlohmann::json j = PlacementJson(p);
  for (const char* f : {"axis_error_deg", "thickness_error_mm", "prism_dpt", "prism_base_deg",
                        "tilt_arcmin", "decentration_magnitude_mm"}) {
    ASSERT_TRUE(j.contains(f)) << f;
    ASSERT_TRUE(j.contains(std::string(f) + "_u")) << f;
    ASSERT_TRUE(j.contains(std::string(f) + "_determined")) << f;
  }
  EXPECT_NEAR(j["axis_error_deg"].get<double>(), 4.0, 0.05);
  EXPECT_TRUE(j["decentration_mm_u"][0].is_null());  // x undetermined on a torus
  EXPECT_FALSE(j["decentration_mm_determined"][0].get<bool>());
  EXPECT_TRUE(j["decentration_magnitude_mm_determined"].get<bool>());  // across the slide
  EXPECT_FALSE(j["decentration_mm_applicable"][0].get<bool>());
  EXPECT_TRUE(j["half_turn_symmetric"].get<bool>());
  EXPECT_TRUE(j["thickness_error_mm_determined"].get<bool>());
  EXPECT_GT(j["prism_dpt_u"].get<double>(), 0.0);
  EXPECT_EQ(j["made_from_design"].size(), 4u);
  EXPECT_EQ(j["criteria"].size(), 4u);
  EXPECT_EQ(j["criteria"][0]["name"], "axis_deg");
}

TEST(AnsiAxisTable, LimitsAtEachBoundary) {
  const AxisToleranceTable& t = AnsiZ80AxisTable();
  EXPECT_TRUE(std::isnan(AxisToleranceDeg(t, 0.0)));
  EXPECT_TRUE(std::isnan(AxisToleranceDeg(t, 0.119)));
  const std::vector<std::pair<double, double>> cases = {
      {0.12, 14}, {0.25, 14}, {0.251, 7}, {0.50, 7}, {0.501, 5}, {0.75, 5},
      {0.751, 3}, {1.50, 3},  {1.501, 2}, {4.0, 2},  {12.0, 2}};
  for (const auto& [cyl, limit] : cases) EXPECT_DOUBLE_EQ(AxisToleranceDeg(t, cyl), limit) << cyl;
}

void WriteText(const std::filesystem::path& path, const std::string& text) {
  std::ofstream(path) << text;
}

TEST(ReadFixtureFile, ReadsARigidMatrix) {
  const auto dir = testing::ScratchDir();
  const Rigid3d f = Fixture();
  nlohmann::json j;
  j["design_from_machine"] = nlohmann::json::array();
  const Mat4 m = f.ToMatrix4();
  for (int r = 0; r < 4; ++r) j["design_from_machine"].push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  WriteText(dir / "fixture.json", j.dump());
  EXPECT_TRUE(testing::PosesNear(ReadFixtureFile(dir / "fixture.json"), f, 1e-9, 1e-6));
}

TEST(ReadFixtureFile, RefusesEverythingElseInOneLineNamingFileAndField) {
  const auto dir = testing::ScratchDir();
  const std::string id = "[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"[1,2]", "expected an object"},
      {"{}", "missing field design_from_machine"},
      {"{\"design_from_machine\": " + id + ", \"design_from_machine\": " + id + "}",
       "'design_from_machine' appears twice"},
      {"{\"design_from_machine\": " + id + ", \"scale\": 1}", "unknown field 'scale'"},
      {"{\"design_from_machine\": [[1,0,0,0],[0,1,0,0],[0,0,1,0]]}", "4 rows of 4 numbers"},
      {"{\"design_from_machine\": [[1,0,0,0],[0,1,0,0],[0,0,1],[0,0,0,1]]}", "row 2 needs 4"},
      {"{\"design_from_machine\": [[1,0,0,0],[0,1,0,0],[0,0,1,\"a\"],[0,0,0,1]]}",
       "design_from_machine[2][3] is not a number"},
      {"{\"design_from_machine\": [[1,0,0,1e999],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}",
       "not valid JSON"},  // beyond double range
      {"{\"design_from_machine\": [[1,0.001,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}",
       "not orthonormal"},
      {"{\"design_from_machine\": [[-1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}", "reflection"},
      {"{\"design_from_machine\": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,1,1]]}", "0 0 0 1"},
      {"{\"design_from_machine\": ", "not valid JSON"},
  };
  int k = 0;
  for (const auto& [text, expected] : cases) {
    const auto path = dir / ("f" + std::to_string(k++) + ".json");
    WriteText(path, text);
    try {
      ReadFixtureFile(path);
      ADD_FAILURE() << "accepted " << text;
    } catch (const InvalidInputError& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find(path.string()), std::string::npos) << m;
      EXPECT_NE(m.find(expected), std::string::npos) << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    }
  }
  EXPECT_THROW(ReadFixtureFile(dir / "missing.json"), IoError);
}

metrology::SyntheticMeasurement ProbedSample(const ExactSurface& design, double probe_mm) {
  metrology::MeasurementSpec spec;
  spec.probe_radius_mm = probe_mm;
  spec.noise_sigma_um = 0.3;
  spec.measurement_from_design = Fixture().Inverse();
  return metrology::GenerateMeasurement(design, spec);
}

TEST(ProbeRadius, AForgottenRadiusIsFoundAndWarned) {
  // A sphere (the ball centres lie on a concentric sphere: the fit slides freely) and a freeform.
  // (A toric's centres fitted with radius 0 creep along its weak slide off the face: there the
  // diagnostic says it has too few points, see APoseOffTheFaceGivesNoRadius.)
  for (const bool sphere : {false, true}) {
  const auto freeform = testing::TestFreeform();
  const auto ball = testing::TestSphere();
  const ExactSurface& design = sphere ? static_cast<const ExactSurface&>(ball) : freeform;
  const auto m = ProbedSample(design, 1.0);
  // Read with radius 0: the ball centres themselves are fitted to the design.
  registration::ExactRefinementOptions o;
  o.robust_kernel = registration::RobustKernel::kNone;  // every residual is off by about 1 mm
  const auto fit = registration::RefineExact(design, m.centres.points, Fixture(), o);
  // The offset surface is no surface of the design's radii: the fit leaves micrometres of
  // residual (and on a torus creeps along its weakly determined slide without converging).
  EXPECT_GT(fit.residual_rms_um, 1.0) << fit.message;
  std::cout << (sphere ? "sphere" : "freeform") << " centres fitted with radius 0: "
            << fit.message << ", rms " << fit.residual_rms_um << " um\n";
  const ProbeRadiusDiagnostic d =
      DiagnoseProbeRadius(design, m.centres.points, fit.design_from_measurement, 0.0);
  EXPECT_TRUE(d.converged);
  EXPECT_NEAR(d.radius_mm, 1.0, 0.002);
  EXPECT_GT(d.u_mm, 0.0);
  EXPECT_LT(d.u_mm, 0.002);
  const std::string prefix = "the points fit best with a probe radius of ";
  ASSERT_EQ(d.warning.rfind(prefix, 0), 0u) << d.warning;
  EXPECT_NEAR(std::stod(d.warning.substr(prefix.size())), 1.0, 0.002) << d.warning;
  EXPECT_NE(d.warning.find(" mm (±0.000"), std::string::npos) << d.warning;
  EXPECT_NE(d.warning.find("), not 0: check --probe-radius"), std::string::npos) << d.warning;
  std::cout << "forgotten radius: " << d.radius_mm << " +- " << d.u_mm << " mm; " << d.warning
            << "\n";
  const nlohmann::json j = ProbeRadiusJson(d);
  EXPECT_NEAR(j["best_fit_radius_mm"].get<double>(), 1.0, 0.002);
  EXPECT_EQ(j["warning"].get<std::string>(), d.warning);
  }
}

TEST(ProbeRadius, TheRightRadiusGivesNoWarning) {
  for (const bool sphere : {false, true}) {
    const auto toric = testing::TestToric();
    const auto ball = testing::TestSphere();
    const ExactSurface& design = sphere ? static_cast<const ExactSurface&>(ball) : toric;
    const auto m = ProbedSample(design, 1.0);
    const ProbeRadiusDiagnostic d =
        DiagnoseProbeRadius(design, m.centres.points, Fixture(), 1.0);
    EXPECT_TRUE(d.converged) << sphere;
    EXPECT_NEAR(d.radius_mm, 1.0, 0.002) << sphere;
    EXPECT_TRUE(d.warning.empty()) << d.warning;
    EXPECT_TRUE(ProbeRadiusJson(d)["warning"].is_null());
    std::cout << (sphere ? "sphere" : "toric") << " read with 1 mm: " << d.radius_mm << " +- "
              << d.u_mm << " mm\n";
  }
}

// Issue 33.1: a form error pulls the fitted offset too (a progressive with 2 um of astigmatism
// at 30 deg, measured with exactly the radius given, fitted 1.038 mm), but leaves most of its
// residual behind: no probe-radius warning, while the same freeform read with a radius 50 um off
// is warned of, the offset explaining its residual.
TEST(ProbeRadius, AFormErrorIsNoProbeRadiusAlarm) {
  const auto design = testing::TestFreeform();
  metrology::MeasurementSpec spec;
  spec.probe_radius_mm = 1.0;
  spec.noise_sigma_um = 0.3;
  spec.astig_amplitude_um = 2.0;
  spec.astig_axis_deg = 30.0;
  spec.measurement_from_design = Fixture().Inverse();
  const auto m = metrology::GenerateMeasurement(design, spec);
  const ProbeRadiusDiagnostic astig = DiagnoseProbeRadius(design, m.centres.points, Fixture(), 1.0);
  std::cout << "2 um astigmatism, radius 1 mm given: rho " << astig.radius_mm << " +- "
            << astig.u_mm << " mm, offset explains " << astig.explained_fraction << "\n";
  EXPECT_TRUE(astig.converged);
  EXPECT_LT(astig.explained_fraction, 0.75);
  EXPECT_TRUE(astig.warning.empty()) << astig.warning;
  spec.astig_amplitude_um = 0.0;
  spec.probe_radius_mm = 1.05;
  const auto wrong = metrology::GenerateMeasurement(design, spec);
  const ProbeRadiusDiagnostic d = DiagnoseProbeRadius(design, wrong.centres.points, Fixture(), 1.0);
  std::cout << "radius 1.05 mm read as 1: rho " << d.radius_mm << ", offset explains "
            << d.explained_fraction << "\n";
  EXPECT_NEAR(d.radius_mm, 1.05, 0.003);
  EXPECT_GT(d.explained_fraction, 0.9);
  EXPECT_FALSE(d.warning.empty());
  // A scanner's million is thinned to every k-th centre (max_points): the same finding from
  // fewer points, its uncertainty larger by about the square root of k.
  ProbeRadiusOptions thin;
  thin.max_points = wrong.centres.size() / 4;
  const ProbeRadiusDiagnostic t =
      DiagnoseProbeRadius(design, wrong.centres.points, Fixture(), 1.0, thin);
  EXPECT_LE(static_cast<size_t>(t.points_used), thin.max_points + 1);
  EXPECT_NEAR(t.radius_mm, d.radius_mm, 5 * t.u_mm);
  EXPECT_NEAR(t.u_mm / d.u_mm, 2.0, 0.5);
  EXPECT_FALSE(t.warning.empty());
}

TEST(ProbeRadius, APoseOffTheFaceGivesNoRadius) {
  // A pose that leaves most points off the face gives no radius (and no warning).
  const auto design = testing::TestToric();
  const auto m = ProbedSample(design, 1.0);
  const Rigid3d far = Rigid3d(Eigen::Quaterniond::Identity(), Vec3(0, 40, 0)) * Fixture();
  const ProbeRadiusDiagnostic off = DiagnoseProbeRadius(design, m.centres.points, far, 0.0);
  EXPECT_FALSE(off.converged);
  EXPECT_TRUE(off.warning.empty());
  EXPECT_NE(off.note.find("points lie on the design's face"), std::string::npos) << off.note;
}

TEST(PlacementPanel, RendersTheFiguresAndVerdicts) {
  const auto design = testing::TestToric();
  const double beta = std::atan(0.25 / 50.0) / kDeg;
  const Placement p = PlacementOf(design, MadeFromDesign(4.0, beta, Vec3(0, 0.3, 0.12)));
  const reports::PlacementPanelData d = PanelDataOf(p);
  EXPECT_TRUE(d.draw_axis);
  EXPECT_FALSE(d.draw_decentration);  // x does not apply to a torus (its slide)
  EXPECT_EQ(d.decentration_missing, "not applicable");
  EXPECT_TRUE(d.draw_prism);
  ASSERT_EQ(d.rows.size(), 8u);
  EXPECT_EQ(d.rows[0].verdict, Verdict::kFail);
  const auto png = testing::ScratchDir() / "placement_panel.png";
  reports::WritePlacementPanelPng(d, 520, 520, png);
  EXPECT_GT(std::filesystem::file_size(png), 1000u);
  std::cout << "placement panel: " << png.string() << "\n";
}

}  // namespace
}  // namespace lensqc::qc
