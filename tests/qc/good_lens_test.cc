// Issue 26: a verdict is a promise both ways. Lenses measured as a lab measures them (1 mm raster
// of 1 mm probe-ball centres, 0.3 um noise, a fixture with a known design_from_machine): good ones
// pass, bad ones fail, whatever symmetry the design has.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "qc/check/check.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {
namespace fs = std::filesystem;
constexpr double kDeg = M_PI / 180.0;

// The fixture of the machine: where the design should sit (a few mm and degrees from identity).
Rigid3d Fixture() {
  return Rigid3d::FromAxisAngle(Vec3(0.1, -0.2, 1.0), 7 * kDeg, Vec3(1.2, -0.8, 3.0));
}

// E: a twist about z (deg), a tilt about x (arcmin) and a translation, in the design frame.
Rigid3d MadeError(double twist_deg, double tilt_arcmin, const Vec3& t) {
  return Rigid3d(Eigen::Quaterniond(Eigen::AngleAxisd(twist_deg * kDeg, Vec3::UnitZ())) *
                     Eigen::Quaterniond(Eigen::AngleAxisd(tilt_arcmin / 60 * kDeg, Vec3::UnitX())),
                 t);
}

struct Lens {
  nurbs::SampleDesignSpec design;
  Rigid3d made_error;              // E: made = E * design
  double held_turn_deg = 0;        // the machine holds the lens turned by this about design z
  double noise_um = 0.3;
  uint64_t seed = 1;
  double bump_um = 0;
  double astig_um = 0;             // an astigmatic form error (make-sample's --astig), axis 30
  bool reference_points = false;   // a progressive's DRP 0,8; NRP 0,-16; PRP 0,0
};

// Writes the lens (design, measurement, fixture) and checks it as a lab would.
CheckResult CheckLens(const Lens& lens, const std::string& name) {
  const fs::path dir = lensqc::testing::ScratchRoot() / ("good-lens-" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  const auto surface = nurbs::MakeSampleDesign(lens.design);
  metrology::MeasurementSpec m;
  m.raster_step_mm = 1.0;
  m.aperture_diameter_mm = 60;
  m.probe_radius_mm = 1.0;
  m.noise_sigma_um = lens.noise_um;
  m.seed = lens.seed;
  // The made lens E * design lies where the fixture's inverse puts the design frame; held turned.
  m.measurement_from_design = Fixture().Inverse() * lens.made_error *
                              Rigid3d::FromAxisAngle(Vec3::UnitZ(), lens.held_turn_deg * kDeg,
                                                     Vec3::Zero());
  if (lens.bump_um > 0) {
    m.bump_amplitude_um = lens.bump_um;
    m.bump_centre_mm = Vec2(10, -5);
    m.bump_sigma_mm = 3;
  }
  m.astig_amplitude_um = lens.astig_um;
  m.astig_axis_deg = 30;
  const metrology::SyntheticMeasurement truth = metrology::GenerateMeasurement(*surface, m);
  nurbs::WriteDesign(*surface, dir / "design.step");
  metrology::WriteXyz(truth.centres, dir / "measured.xyz", "good lens test", 17);
  const Mat4 f = Fixture().ToMatrix4();
  std::ofstream fixture(dir / "fixture.json");
  fixture.precision(17);
  fixture << "{\"design_from_machine\": [";
  for (int r = 0; r < 4; ++r)
    fixture << (r ? ", [" : "[") << f(r, 0) << ", " << f(r, 1) << ", " << f(r, 2) << ", "
            << f(r, 3) << "]";
  fixture << "]}";
  fixture.close();
  CheckOptions o;
  o.design_path = dir / "design.step";
  o.measured_path = dir / "measured.xyz";
  o.probe_radius_mm = 1.0;
  o.refractive_index = lens.design.refractive_index;
  o.aperture_mm = 60;
  o.fixture_path = dir / "fixture.json";
  o.registration.depth_buffer_stage = false;  // the stage's own tests cover it; these the verdict
  if (lens.reference_points) {
    std::ofstream(dir / "points.json") << R"({"DRP": [0, 8], "NRP": [0, -16], "PRP": [0, 0]})";
    o.reference_points_path = dir / "points.json";
    o.lens_type = LensType::kProgressive;
  }
  CheckResult r = RunCheck(o);
  std::cout << name << ": " << ToString(r.verdict) << " (" << r.reason << ")\n";
  return r;
}

const Criterion* Find(const CheckResult& r, const std::string& name) {
  for (const Criterion& c : r.criteria)
    if (c.name == name) return &c;
  return nullptr;
}

nurbs::SampleDesignSpec Toric() {
  nurbs::SampleDesignSpec s;
  s.kind = nurbs::SampleDesignKind::kToric;
  s.radius_x_mm = 80;
  s.radius_y_mm = 100;
  s.axis_deg = 20;
  return s;
}

nurbs::SampleDesignSpec Progressive() {
  nurbs::SampleDesignSpec s;
  s.kind = nurbs::SampleDesignKind::kProgressive;
  return s;
}

TEST(GoodLens, AToricHeldTurnedByAHalfTurnPassesUnderItsFixture) {
  Lens lens;
  lens.design = Toric();
  lens.made_error = MadeError(0.5, 2, Vec3(0.1, -0.1, 0.02));
  lens.held_turn_deg = 180;
  const CheckResult r = CheckLens(lens, "toric-half-turn");
  ASSERT_TRUE(r.lens_placement) << r.reason;
  EXPECT_TRUE(r.lens_placement->half_turn_symmetric);
  EXPECT_NEAR(r.lens_placement->axis_error_deg.value, 0.5, 0.05);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
}

TEST(GoodLens, AnUpsideDownProgressiveFails) {
  Lens lens;
  lens.design = Progressive();
  lens.held_turn_deg = 180;
  lens.reference_points = true;
  const CheckResult r = CheckLens(lens, "pal-upside-down");
  EXPECT_EQ(r.verdict, Verdict::kFail) << r.reason;
}

TEST(GoodLens, AProgressiveTurned30DegreesFailsOnItsReferencePoints) {
  // Its cylinder at the PRP is nil, so no axis criterion: the power where the fixture puts the
  // DRP and NRP is what shows the turn.
  Lens lens;
  lens.design = Progressive();
  lens.made_error = MadeError(30, 0, Vec3::Zero());
  lens.reference_points = true;
  const CheckResult r = CheckLens(lens, "pal-turned-30");
  EXPECT_EQ(r.verdict, Verdict::kFail) << r.reason;
  ASSERT_TRUE(r.reference_power);
  EXPECT_EQ(r.reference_power->frame, "fixture");
}

TEST(GoodLens, ASpheresPrismIsJudgedAndItsDecentrationDoesNotApply) {
  Lens lens;
  lens.design.kind = nurbs::SampleDesignKind::kSphere;
  lens.made_error = MadeError(3, 3, Vec3(0.15, 0.1, 0.03));
  const CheckResult r = CheckLens(lens, "sphere");
  ASSERT_TRUE(r.lens_placement) << r.reason;
  const Criterion* prism = Find(r, "prism_dpt");
  ASSERT_NE(prism, nullptr);
  EXPECT_EQ(prism->verdict, Verdict::kPass);
  EXPECT_EQ(Find(r, "decentration_mm"), nullptr);
  EXPECT_EQ(Find(r, "axis_deg"), nullptr);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
}

TEST(GoodLens, ReferencePointPowerOfANoiseOnlyProgressiveIsPreciseAndUnbiased) {
  Lens lens;
  lens.design = Progressive();
  lens.made_error = MadeError(0.3, 1, Vec3(0.05, 0.1, 0.01));
  lens.reference_points = true;
  const CheckResult r = CheckLens(lens, "pal-noise-only");
  ASSERT_TRUE(r.reference_power) << r.reason;
  for (const PointPower& p : r.reference_power->points) {
    if (p.name == "PRP") continue;
    ASSERT_TRUE(p.fitted) << p.name << ": " << p.note;
    std::cout << p.name << ": dM " << p.error.mean_sphere_error_dpt << " +- "
              << p.u_mean_sphere_dpt << " D, dC " << p.error.cylinder_error_dpt << " (raw "
              << p.cylinder_error_raw_dpt << ") +- " << p.u_cylinder_error_dpt << " D\n";
    EXPECT_LE(p.u_mean_sphere_dpt, 0.02) << p.name;
    EXPECT_LE(p.u_cylinder_error_dpt, 0.02 * 2) << p.name;  // 2 u_J: u_J <= 0.02
    EXPECT_LT(std::abs(p.error.mean_sphere_error_dpt), 3 * p.u_mean_sphere_dpt + 0.01) << p.name;
  }
  EXPECT_LE(r.reference_power->u_addition_error_dpt, 0.03);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
}

// Issue 33.2: a power P95 that the measurement's noise alone explains is never a fail: at 1 um
// of noise and n = 1.67 a perfect progressive's cylinder P95 is noise; a real power error well
// above the noise still fails.
TEST(GoodLens, PowerTheNoiseAloneExplainsIsTooNoisyToJudgeNeverAFail) {
  Lens lens;
  lens.design = Progressive();
  lens.design.refractive_index = 1.67;
  lens.noise_um = 1.0;
  lens.seed = 4;
  const CheckResult r = CheckLens(lens, "noisy-pal");
  ASSERT_NE(r.verdict, Verdict::kError) << r.reason;
  EXPECT_NE(r.verdict, Verdict::kFail) << r.reason;
  const Criterion* cyl = Find(r, "cylinder_dpt");
  ASSERT_NE(cyl, nullptr);
  std::cout << "cylinder P95 " << cyl->value << " D, noise alone "
            << r.uncertainty.noise_power.cylinder.p95_abs_dpt << " D, U " << cyl->uncertainty << "\n";
  if (cyl->verdict != Verdict::kPass) {
    EXPECT_EQ(cyl->verdict, Verdict::kIndeterminate);
    EXPECT_NE(cyl->note.find("too noisy to judge power"), std::string::npos) << cyl->note;
  }
  // The same noise over a 100 um astigmatic error (cylinder P95 about 0.7 D): a fail.
  lens.astig_um = 100;
  CheckResult bad = CheckLens(lens, "noisy-astigmatic-pal");
  CheckOptions o = bad.options;
  o.tolerances.pv_um = o.tolerances.rms_um = std::nan("");  // the power alone decides
  o.reference_points_path.clear();
  bad = RunCheck(o);
  ASSERT_NE(bad.verdict, Verdict::kError) << bad.reason;
  const Criterion* bad_cyl = Find(bad, "cylinder_dpt");
  ASSERT_NE(bad_cyl, nullptr);
  std::cout << "astigmatic: cylinder P95 " << bad_cyl->value << " D, noise alone "
            << bad.uncertainty.noise_power.cylinder.p95_abs_dpt << " D\n";
  EXPECT_EQ(bad_cyl->verdict, Verdict::kFail) << Describe(*bad_cyl);
}

// Issue 33.7: one PRP. The reference-point file's is the placement's; a --prp-mm that names
// another is an error, not a silent choice.
TEST(GoodLens, ThePrpComesFromOnePlace) {
  Lens lens;
  lens.design = Progressive();
  lens.reference_points = true;
  const CheckResult first = CheckLens(lens, "one-prp");
  ASSERT_NE(first.verdict, Verdict::kError) << first.reason;
  CheckOptions o = first.options;
  const fs::path points = fs::path(o.reference_points_path).parent_path() / "points2.json";
  std::ofstream(points) << R"({"DRP": [0, 8], "NRP": [0, -16], "PRP": [0, 2]})";
  o.reference_points_path = points;
  const CheckResult from_file = RunCheck(o);
  ASSERT_TRUE(from_file.lens_placement) << from_file.reason;
  EXPECT_EQ(from_file.lens_placement->prp_mm, Vec2(0, 2));
  o.prp_mm = {1, 1};
  const CheckResult both = RunCheck(o);
  EXPECT_EQ(both.verdict, Verdict::kError);
  EXPECT_NE(both.reason.find("disagrees with the PRP"), std::string::npos) << both.reason;
}

TEST(GoodLens, PointsOutsideASmallJudgedAreaAreCountedAndWarnedOf) {
  Lens lens;
  lens.design = Progressive();
  lens.bump_um = 30;  // at (10, -5): outside a 12 mm disc
  CheckResult r = CheckLens(lens, "small-aperture");
  ASSERT_NE(r.verdict, Verdict::kError) << r.reason;
  EXPECT_EQ(r.verdict, Verdict::kFail);  // the whole lens: the bump fails PV
  // The same lens judged over 24 mm: the bump lies outside, and the check says so.
  CheckOptions o = r.options;
  o.aperture_mm = 24;
  const CheckResult s = RunCheck(o);
  ASSERT_NE(s.verdict, Verdict::kError) << s.reason;
  EXPECT_GT(s.outside.count, 1000u);
  EXPECT_GT(s.outside.max_abs_deviation_um, 20.0);
  EXPECT_FALSE(s.outside.warning.empty());
  bool warned = false;
  for (const std::string& w : s.warnings) warned |= w == s.outside.warning;
  EXPECT_TRUE(warned);
  const fs::path out = fs::path(o.measured_path).parent_path() / "out";
  WriteCheckOutputs(s, out);
  std::ifstream in(out / "result.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["outside_judged_area"]["points"].get<size_t>(), s.outside.count);
  EXPECT_GT(j["outside_judged_area"]["max_abs_deviation_um"].get<double>(), 20.0);
  EXPECT_EQ(j["outside_judged_area"]["warning"].get<std::string>(), s.outside.warning);
}

}  // namespace
}  // namespace lensqc::qc
