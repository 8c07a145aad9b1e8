// Issue 29 in the check: the lens's back vertex power from the measured back (a make-sample
// --side back toric, measured as a lab measures it) and a spherical front (--front-radius-mm),
// --centre-thickness-mm and --rx, judged against the prescription.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "core/sag_grid.h"
#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "qc/check/check.h"
#include "qc/lens/json_io.h"
#include "test_util.h"

namespace lensqc::qc {
// Named, not anonymous: the unity build puts this file beside good_lens_test.cc.
namespace lens_power_check {
namespace fs = std::filesystem;
constexpr double kDeg = M_PI / 180.0;
constexpr double kN = 1.53;
constexpr double kThicknessMm = 4.0;
// The front: +6 D; the back: -4 D in the meridian at 20 deg, -6 D at 110 deg (surface powers).
const double kFrontRadiusMm = 1000 * (kN - 1) / 6.0;

nurbs::SampleDesignSpec ToricBack() {
  nurbs::SampleDesignSpec s;
  s.kind = nurbs::SampleDesignKind::kToric;
  s.side = nurbs::SampleSide::kBack;
  s.radius_x_mm = 1000 * (kN - 1) / 4.0;
  s.radius_y_mm = 1000 * (kN - 1) / 6.0;
  s.axis_deg = 20;
  return s;
}

// The fixture: where the design should sit on the machine.
Rigid3d Fixture() {
  return Rigid3d::FromAxisAngle(Vec3(0.1, -0.2, 1.0), 7 * kDeg, Vec3(1.2, -0.8, 3.0));
}

struct LensRun {
  std::string rx;
  double twist_deg = 0;     // the made back turned about the design's z (under the fixture)
  bool fixture = false;
  bool thickness = true;
  bool other_file = false;  // the front as --other-design other.sdf (4 mm below), no gauge
};

CheckOptions WriteLens(const LensRun& run, const std::string& name) {
  const fs::path dir = lensqc::testing::ScratchRoot() / ("lens-power-" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  const auto surface = nurbs::MakeSampleDesign(ToricBack());
  metrology::MeasurementSpec m;
  m.raster_step_mm = 1.0;
  m.aperture_diameter_mm = 50;
  m.probe_radius_mm = 1.0;
  m.noise_sigma_um = 0.1;
  const Rigid3d made = Rigid3d::FromAxisAngle(Vec3::UnitZ(), run.twist_deg * kDeg, Vec3::Zero());
  m.measurement_from_design = (run.fixture ? Fixture().Inverse() : Rigid3d()) * made;
  const metrology::SyntheticMeasurement truth = metrology::GenerateMeasurement(*surface, m);
  nurbs::WriteDesign(*surface, dir / "design.step");
  metrology::WriteXyz(truth.centres, dir / "measured.xyz", "lens power test", 17);
  std::ofstream(dir / "points.json") << R"({"DRP": [0, 0], "PRP": [0, 0]})";
  CheckOptions o;
  o.design_path = dir / "design.step";
  o.measured_path = dir / "measured.xyz";
  o.probe_radius_mm = 1.0;
  o.refractive_index = kN;
  o.aperture_mm = 50;
  o.registration.depth_buffer_stage = false;
  o.reference_points_path = dir / "points.json";
  if (run.other_file) {
    // The +6 D front in the back's design coordinates: a DCS sag grid, z = -t + sag.
    SagGrid g;
    g.columns = g.rows = 121;
    g.width_mm = g.height_mm = 60;
    g.z_mm.resize(static_cast<size_t>(g.columns * g.rows));
    for (int row = 0; row < g.rows; ++row)
      for (int c = 0; c < g.columns; ++c) {
        const double r2 = g.X(c) * g.X(c) + g.Y(row) * g.Y(row), r = kFrontRadiusMm;
        g.At(c, row) = -kThicknessMm + r2 / (r * (1 + std::sqrt(1 - r2 / (r * r))));
      }
    WriteSagGrid(g, dir / "other.sdf", SagGridWriteOptions{9});
    o.other_design_path = dir / "other.sdf";
  } else {
    o.front_radius_mm = kFrontRadiusMm;
    if (run.thickness) o.centre_thickness_mm = kThicknessMm;
  }
  o.rx = run.rx;
  if (run.fixture) {
    // nlohmann writes doubles to round-trip precision.
    std::ofstream(dir / "fixture.json")
        << nlohmann::json{{"design_from_machine", RigidJson(Fixture())}}.dump();
    o.fixture_path = dir / "fixture.json";
    o.axis_deg = kUnset;  // the placement's own axis criterion is not what this test judges
  }
  return o;
}

const Criterion* Find(const CheckResult& r, const std::string& name) {
  for (const Criterion& c : r.criteria)
    if (c.name == name) return &c;
  return nullptr;
}

// By hand: a spherical front commutes with the back, so each principal meridian is the scalar
// thick-lens formula Fv = F2 + F1 / (1 - (t / n) F1).
double ByHandDpt(double f2_dpt) {
  const double f1 = 6.0, tau = kThicknessMm / 1000 / kN;
  return f2_dpt + f1 / (1 - tau * f1);
}

TEST(CheckLensPower, AMadeToricBackGivesTheThickLensFormulaAndPassesItsPrescription) {
  // +2.10 -2.00 x 20: the lens's 2.0956 -2.00 x 20 within 0.005 D.
  const CheckResult r = RunCheck(WriteLens({"+2.10 -2.00 20"}, "exact"));
  ASSERT_TRUE(r.lens_power) << r.reason;
  const LensPointReading* drp = r.lens_power->Find("DRP");
  ASSERT_TRUE(drp);
  const double sphere = ByHandDpt(-4.0), across = ByHandDpt(-6.0);  // 2.0956, 0.0956
  EXPECT_NEAR(drp->design.sphere_dpt, sphere, 1e-5);
  EXPECT_NEAR(drp->design.cylinder_dpt, across - sphere, 1e-5);
  // make-sample --side back keeps x and y (mirrored in z): the back's 20 deg is the lens's 20,
  // not 160 as a turned-over frame would read.
  EXPECT_NEAR(drp->design.axis_deg, 20.0, 1e-3);
  ASSERT_TRUE(drp->made_known);
  std::cout << "DRP design " << drp->design.sphere_dpt << " " << drp->design.cylinder_dpt << " x "
            << drp->design.axis_deg << ", made " << drp->made.sphere_dpt << " "
            << drp->made.cylinder_dpt << " x " << drp->made.axis_deg << ", by hand " << sphere
            << " " << across - sphere << " x 20\n";
  EXPECT_NEAR(drp->made.sphere_dpt, drp->design.sphere_dpt, 0.01);
  EXPECT_NEAR(drp->made.cylinder_dpt, drp->design.cylinder_dpt, 0.01);
  EXPECT_NEAR(drp->made.axis_deg, 20.0, 0.3);
  EXPECT_NEAR(drp->thickness_mm, kThicknessMm, 1e-6);
  EXPECT_LT(r.lens_power->prp_prism->prism_dpt, 1e-4);
  EXPECT_TRUE(r.lens_power->design_gives_rx);
  ASSERT_TRUE(Find(r, "lens.DRP.sphere_error_dpt"));
  EXPECT_EQ(Find(r, "lens.DRP.sphere_error_dpt")->verdict, Verdict::kPass);
  EXPECT_EQ(Find(r, "lens.DRP.axis_error_deg")->verdict, Verdict::kPass);
  EXPECT_EQ(Find(r, "design_rx.DRP.sphere_error_dpt")->verdict, Verdict::kPass);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
  // result.json's lens_power object.
  const nlohmann::json j = LensPowerJson(*r.lens_power);
  EXPECT_NEAR(j["points"]["DRP"]["sphere_dpt"].get<double>(), sphere, 0.01);
  EXPECT_EQ(j["thickness_source"], "gauge");
  EXPECT_TRUE(j["points"]["DRP"].contains("sphere_u_dpt"));
}

TEST(CheckLensPower, APrescriptionHalfADioptreOffFailsOnTheSphereAndTheDesign) {
  const CheckResult r = RunCheck(WriteLens({"+2.60 -2.00 20"}, "rx-off"));
  ASSERT_TRUE(r.lens_power) << r.reason;
  EXPECT_EQ(r.verdict, Verdict::kFail);
  EXPECT_FALSE(r.lens_power->design_gives_rx);
  EXPECT_EQ(Find(r, "design_rx.DRP.sphere_error_dpt")->verdict, Verdict::kFail);
  EXPECT_EQ(Find(r, "lens.DRP.sphere_error_dpt")->verdict, Verdict::kFail);
  EXPECT_NEAR(Find(r, "lens.DRP.sphere_error_dpt")->value, 0.504, 0.01);
  EXPECT_NE(r.lens_power->notes.front().find("the design does not give the prescription"),
            std::string::npos);
  EXPECT_NE(r.reason.find("sphere"), std::string::npos) << r.reason;
}

TEST(CheckLensPower, WithoutAPrescriptionTheFiguresAreGivenNotJudged) {
  const CheckResult r = RunCheck(WriteLens({""}, "no-rx"));
  ASSERT_TRUE(r.lens_power) << r.reason;
  EXPECT_TRUE(r.lens_power->criteria.empty());
  EXPECT_NE(r.lens_power->notes.front().find("no prescription"), std::string::npos);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
}

// Under a fixture the made back sits where the fixture says: a back cut turned by 4 deg turns the
// lens's cylinder (not only the surface's) by 4 deg.
TEST(CheckLensPower, ABackTurnedFourDegreesUnderAFixtureTurnsTheLensAxis) {
  LensRun run{"+2.10 -2.00 20"};
  run.twist_deg = 4;
  run.fixture = true;
  const CheckResult r = RunCheck(WriteLens(run, "turned"));
  ASSERT_TRUE(r.lens_power) << r.reason;
  const LensPointReading* drp = r.lens_power->Find("DRP");
  ASSERT_TRUE(drp && drp->made_vs_rx);
  std::cout << "turned 4 deg: lens axis error " << drp->made_vs_rx->axis_error_deg << " deg\n";
  EXPECT_NEAR(drp->made_vs_rx->axis_error_deg, 4.0, 0.3);
  EXPECT_NEAR(drp->design_vs_rx->axis_error_deg, 0.0, 1e-3);
  EXPECT_EQ(Find(r, "lens.DRP.axis_error_deg")->verdict, Verdict::kFail);  // ANSI: 2 deg at 2 D
}

// The same lens with its front from a file (--other-design, a DCS sag grid in the design's
// coordinates) and no gauge: the design's 4 mm, the same power as --front-radius-mm; the report
// gets the lens-power table and the error maps, result.json the grid.
TEST(CheckLensPower, AnOtherDesignFileGivesTheLensOfItsFrontRadius) {
  LensRun run{"+2.10 -2.00 20"};
  run.other_file = true;
  const CheckResult r = RunCheck(WriteLens(run, "other-design"));
  ASSERT_TRUE(r.lens_power) << r.reason;
  EXPECT_EQ(r.lens_power->thickness_source, "design");
  EXPECT_NEAR(r.lens_power->thickness_mm, kThicknessMm, 1e-5);
  const LensPointReading* drp = r.lens_power->Find("DRP");
  ASSERT_TRUE(drp);
  EXPECT_NEAR(drp->design.sphere_dpt, ByHandDpt(-4.0), 1e-4);
  EXPECT_NEAR(drp->design.cylinder_dpt, ByHandDpt(-6.0) - ByHandDpt(-4.0), 1e-4);
  EXPECT_NEAR(drp->design.axis_deg, 20.0, 1e-3);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
  ASSERT_TRUE(r.lens_power->grid);
  const LensPowerGrid& g = *r.lens_power->grid;
  std::cout << "grid: " << g.known << " of " << g.xy_mm.size() << " nodes, max |dS| "
            << g.max_abs_sphere_error_dpt << " D, max |dC| " << g.max_abs_cylinder_error_dpt
            << " D\n";
  EXPECT_GT(g.known, 80u);
  EXPECT_LT(g.max_abs_sphere_error_dpt, 0.03);
  EXPECT_LT(g.max_abs_cylinder_error_dpt, 0.05);
  const nlohmann::json j = LensPowerJson(*r.lens_power);
  EXPECT_EQ(j["grid"]["x_mm"].size(), g.xy_mm.size());
  EXPECT_NE(j["other_surface"].get<std::string>().find("other.sdf"), std::string::npos);
  const fs::path out = r.options.measured_path.parent_path() / "out";
  WriteCheckOutputs(r, out);
  EXPECT_GT(fs::file_size(out / "report.png"), 1000u);
}

// The bundled sample lens (samples/lens, scripts/make-samples.sh): its design lens reads the
// thick-lens formula truth.json states, its made lens passes its prescription.
TEST(CheckLensPower, TheBundledSampleLensReadsItsTruth) {
  const fs::path dir = lensqc::testing::SourceDir() / "samples" / "lens";
  std::ifstream in(dir / "truth.json");
  ASSERT_TRUE(in) << dir;
  const nlohmann::json truth = nlohmann::json::parse(in)["lens"];
  CheckOptions o;
  o.design_path = dir / "design.step";
  o.measured_path = dir / "measured.xyz";
  o.probe_radius_mm = 1.0;
  o.refractive_index = truth["refractive_index"].get<double>();
  o.reference_points_path = dir / "reference_points.json";
  o.other_design_path = dir / truth["other_file"].get<std::string>();
  o.rx = "+2.10 -2.00 20";
  const CheckResult r = RunCheck(o);
  ASSERT_TRUE(r.lens_power) << r.reason;
  const LensPointReading* drp = r.lens_power->Find("DRP");
  ASSERT_TRUE(drp);
  const nlohmann::json& want = truth["drp_design_lens"];
  std::cout << "sample lens: design " << drp->design.sphere_dpt << " " << drp->design.cylinder_dpt
            << " x " << drp->design.axis_deg << " (truth " << want["sphere_dpt"] << " "
            << want["cylinder_dpt"] << "), made " << drp->made.sphere_dpt << " "
            << drp->made.cylinder_dpt << " x " << drp->made.axis_deg << "\n";
  // The front is a sag grid on 1 mm nodes: its interpolation leaves about 2e-4 D.
  EXPECT_NEAR(drp->design.sphere_dpt, want["sphere_dpt"].get<double>(), 5e-4);
  EXPECT_NEAR(drp->design.cylinder_dpt, want["cylinder_dpt"].get<double>(), 5e-4);
  EXPECT_NEAR(drp->design.axis_deg, want["axis_deg"].get<double>(), 1e-3);
  EXPECT_NEAR(r.lens_power->thickness_mm, truth["centre_thickness_mm"].get<double>(), 1e-6);
  EXPECT_EQ(r.lens_power->thickness_source, "design");
  EXPECT_NEAR(drp->made.sphere_dpt, drp->design.sphere_dpt, 0.06);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
}

TEST(CheckLensPower, AFrontRadiusWithoutAThicknessIsAOneLineError) {
  LensRun run;
  run.thickness = false;
  const CheckResult r = RunCheck(WriteLens(run, "no-thickness"));
  EXPECT_EQ(r.verdict, Verdict::kError);
  EXPECT_EQ(r.reason,
            "--front-radius-mm needs --centre-thickness-mm (a spherical front carries no thickness)");
  CheckOptions o = WriteLens({"+2 -1"}, "bad-rx");
  const CheckResult bad = RunCheck(o);
  EXPECT_EQ(bad.verdict, Verdict::kError);
  EXPECT_NE(bad.reason.find("--rx"), std::string::npos) << bad.reason;
  o = WriteLens({""}, "both");
  o.other_design_path = o.design_path;
  o.other_face = 0;
  const CheckResult both = RunCheck(o);
  EXPECT_EQ(both.verdict, Verdict::kError);
  EXPECT_NE(both.reason.find("give one"), std::string::npos) << both.reason;
}


// --rx-compensated (the lab's as-worn prescription) judges the lens when given, --rx recorded; its
// errors name it.
TEST(CheckLensPower, TheCompensatedPrescriptionJudgesTheLens) {
  CheckOptions o = WriteLens({"+2.60 -2.00 20"}, "compensated");
  o.rx_compensated = "+0.10 +2.00 110";  // +2.10 -2.00 x 20 in plus-cylinder form
  const CheckResult r = RunCheck(o);
  ASSERT_TRUE(r.lens_power) << r.reason;
  EXPECT_EQ(r.lens_power->judged_against, "compensated");
  EXPECT_TRUE(r.lens_power->design_gives_rx);
  EXPECT_EQ(Find(r, "lens.DRP.sphere_error_dpt")->verdict, Verdict::kPass);
  EXPECT_EQ(r.verdict, Verdict::kPass) << r.reason;
  const nlohmann::json j = LensPowerJson(*r.lens_power);
  EXPECT_EQ(j["prescription"], "+2.60 -2.00 20");
  EXPECT_EQ(j["compensated_prescription"], "+2.10 -2.00 20");
  o.rx_compensated = "+2 -1";
  const CheckResult bad = RunCheck(o);
  EXPECT_EQ(bad.verdict, Verdict::kError);
  EXPECT_EQ(bad.reason.rfind("--rx-compensated must be", 0), 0u) << bad.reason;
}

}  // namespace lens_power_check
}  // namespace lensqc::qc
