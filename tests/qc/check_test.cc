// The per-lens check against known answers: a progressive design with a known misplacement, probe
// radius, noise, a bump and gross outliers. Its figures must match the ideal least-squares fit of
// the exact design to the non-outlier points.
#include "qc/check/check.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "core/log.h"
#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "registration/exact_refinement.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {
namespace fs = std::filesystem;

struct Case {
  fs::path dir, design, measured;
  metrology::SyntheticMeasurement truth;
  std::shared_ptr<const ExactSurface> surface;
};

// One PAL case shared by the suite (generated once into a scratch folder).
const Case& PalCase() {
  static const Case c = [] {
    Case k;
    // One folder per process: CTest runs each test as its own process, in parallel.
    k.dir = lensqc::testing::ScratchRoot() / "qc-pal-case";
    fs::remove_all(k.dir);
    fs::create_directories(k.dir);
    nurbs::SampleDesignSpec spec;
    spec.kind = nurbs::SampleDesignKind::kProgressive;
    k.surface = nurbs::MakeSampleDesign(spec);
    metrology::MeasurementSpec m;
    m.raster_step_mm = 1.0;
    m.aperture_diameter_mm = 60;
    m.probe_radius_mm = 1.0;
    m.noise_sigma_um = 0.4;
    m.measurement_from_design =
        Rigid3d::FromAxisAngle(Vec3(0.3, -0.8, 0.5), 5.0 * M_PI / 180, Vec3(1.5, -2.0, 1.0));
    m.bump_amplitude_um = 3.0;
    m.bump_centre_mm = Vec2(8, -6);
    m.bump_sigma_mm = 3.0;
    m.outlier_count = 3;
    m.outlier_magnitude_um = 40;
    m.seed = 7;
    k.truth = metrology::GenerateMeasurement(*k.surface, m);
    k.design = k.dir / "design.step";
    k.measured = k.dir / "measured.xyz";
    nurbs::WriteDesign(*k.surface, k.design);
    metrology::WriteXyz(k.truth.centres, k.measured, "qc test\naperture_mm=60", 17);
    return k;
  }();
  return c;
}

CheckOptions OptionsFor(const Case& c) {
  CheckOptions o;
  o.design_path = c.design;
  o.measured_path = c.measured;
  o.probe_radius_mm = 1.0;
  o.refractive_index = 1.53;
  return o;
}

TEST(Check, MatchesTheIdealLeastSquaresFitOfTheNonOutliers) {
  const Case& c = PalCase();
  const CheckResult r = RunCheck(OptionsFor(c));
  ASSERT_NE(r.verdict, Verdict::kError) << r.reason;
  EXPECT_TRUE(r.registration.converged);
  // The generated outliers, and only those, are flagged.
  ASSERT_EQ(r.outliers, 3u);
  for (size_t i = 0; i < r.field.is_outlier.size(); ++i) EXPECT_EQ(r.field.is_outlier[i], c.truth.is_outlier[i]) << i;

  // Ideal fit: the true surface points (centre - R n at the truth) of the non-outliers, least
  // squares from the true pose.
  const Rigid3d measurement_from_design = c.truth.design_from_measurement.Inverse();
  std::vector<Vec3> good;
  for (size_t i = 0; i < c.truth.centres.size(); ++i)
    if (!c.truth.is_outlier[i])
      good.push_back(c.truth.centres.points[i] -
                     measurement_from_design.rotation * c.truth.design_normals[i] * 1.0);
  registration::ExactRefinementOptions lsq;
  lsq.robust_kernel = registration::RobustKernel::kNone;
  const auto ideal = registration::RefineExact(*c.surface, good, c.truth.design_from_measurement, lsq);
  ASSERT_TRUE(ideal.converged);
  double sum2 = 0, lo = INFINITY, hi = -INFINITY;
  for (const Vec3& p : good) {
    const double d = c.surface->Project(ideal.design_from_measurement * p).signed_distance_mm * 1e3;
    sum2 += d * d;
    lo = std::min(lo, d);
    hi = std::max(hi, d);
  }
  const double ideal_rms = std::sqrt(sum2 / good.size());
  EXPECT_NEAR(r.deviation.rms_um, ideal_rms, 0.05);
  EXPECT_NEAR(r.deviation.pv_um, hi - lo, 0.05);
  EXPECT_EQ(r.points_used, good.size());

  // The bump shows where it was put: the largest deviation lies near (8, -6) mm.
  size_t worst = 0;
  for (size_t i = 0; i < r.field.deviation_um.size(); ++i)
    if (!r.field.is_outlier[i] && std::isfinite(r.field.deviation_um[i]) &&
        r.field.deviation_um[i] > r.field.deviation_um[worst])
      worst = i;
  EXPECT_LT((r.field.surface_design[worst].head<2>() - Vec2(8, -6)).norm(), 2.0);
  EXPECT_GT(r.deviation.max_um, 2.5);
  // The misplacement in lens terms: tilt 5 deg about an oblique axis has a tilt below 5 deg.
  EXPECT_GT(r.placement.tilt_arcmin, 60.0);
  EXPECT_LT(r.placement.tilt_arcmin, 300.0);
}

// Issue 33.3: a CAD system writes a timestamp into a STEP file's header, so two exports of one
// surface differ in their bytes (and file hashes) but not in their geometry hash; another surface
// has another.
TEST(Check, TheGeometryHashIgnoresTheFileHeader) {
  const std::filesystem::path dir = testing::ScratchDir();
  const std::filesystem::path source = testing::SourceDir() / "samples" / "toric" / "design.step";
  std::string text = testing::ReadText(source);
  const size_t stamp = text.find("'2026-12-14T09:28:43'");
  ASSERT_NE(stamp, std::string::npos);
  text.replace(stamp, 21, "'2026-12-24T13:00:01'");
  std::ofstream(dir / "again.step", std::ios::binary) << text;
  CheckOptions o;
  o.design_path = source;
  const PreparedDesign a = PrepareDesign(o);
  o.design_path = dir / "again.step";
  const PreparedDesign b = PrepareDesign(o);
  EXPECT_NE(a.sha256, b.sha256);
  EXPECT_EQ(a.geometry_sha256.size(), 64u);
  EXPECT_EQ(a.geometry_sha256, b.geometry_sha256);
  o.design_path = testing::SourceDir() / "samples" / "sphere" / "design.step";
  EXPECT_NE(PrepareDesign(o).geometry_sha256, a.geometry_sha256);
}

TEST(Check, VerdictChangesAtTheToleranceWithAGuardBand) {
  const Case& c = PalCase();
  CheckOptions o = OptionsFor(c);
  o.registration.depth_buffer_stage = false;  // same figures, faster; the depth stage is tested above
  o.tolerances.mean_sphere_dpt = kUnset;
  o.tolerances.cylinder_dpt = kUnset;
  o.tolerances.rms_um = kUnset;
  const CheckResult base = RunCheck(o);
  ASSERT_NE(base.verdict, Verdict::kError) << base.reason;
  const double pv = base.deviation.pv_um, u = base.uncertainty.pv_um;
  ASSERT_GT(u, 0.0);
  o.tolerances.pv_um = pv + 2 * u;
  EXPECT_EQ(RunCheck(o).verdict, Verdict::kPass);
  o.tolerances.pv_um = pv;  // within the guard band
  const CheckResult ind = RunCheck(o);
  EXPECT_EQ(ind.verdict, Verdict::kIndeterminate);
  EXPECT_EQ(ExitCode(ind), 1);
  o.tolerances.pv_um = pv - 2 * u;
  const CheckResult fail = RunCheck(o);
  EXPECT_EQ(fail.verdict, Verdict::kFail);
  EXPECT_EQ(ExitCode(fail), 1);
}

TEST(Check, AnUncheckableLensIsAnErrorWithItsReasonAndOnlyAResultFile) {
  const Case& c = PalCase();
  CheckOptions o = OptionsFor(c);
  o.measured_path = c.dir / "does-not-exist.xyz";
  const CheckResult r = RunCheck(o);
  EXPECT_EQ(r.verdict, Verdict::kError);
  EXPECT_EQ(ExitCode(r), 2);
  EXPECT_NE(r.reason.find("does-not-exist.xyz"), std::string::npos) << r.reason;
  const fs::path out = testing::ScratchDir();
  WriteCheckOutputs(r, out);
  EXPECT_FALSE(fs::exists(out / "report.png"));
  std::ifstream in(out / "result.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["verdict"], "error");
  EXPECT_NE(j["reason"].get<std::string>().find("does-not-exist"), std::string::npos);
}

TEST(Check, WritesTheThreeOutputsWithTheReliedOnFields) {
  const Case& c = PalCase();
  CheckOptions o = OptionsFor(c);
  o.registration.depth_buffer_stage = false;
  o.lens_id = "L-001";
  const CheckResult r = RunCheck(o);
  ASSERT_NE(r.verdict, Verdict::kError) << r.reason;
  const fs::path out = testing::ScratchDir();
  WriteCheckOutputs(r, out);
  EXPECT_TRUE(fs::file_size(out / "report.png") > 10000);
  EXPECT_TRUE(fs::file_size(out / "report.pdf") > 10000);
  std::ifstream in(out / "result.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  for (const char* key : {"lensqc_version", "lens_id", "design", "measurement", "registration",
                          "deviation", "verdict", "options"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["lens_id"], "L-001");
  EXPECT_EQ(j["design"]["sha256"].get<std::string>().size(), 64u);
  EXPECT_EQ(j["measurement"]["points_read"], c.truth.centres.size());
  EXPECT_EQ(j["measurement"]["outliers"], 3);
  EXPECT_DOUBLE_EQ(j["measurement"]["probe_radius_mm"], 1.0);
  const auto& m = j["registration"]["design_from_measurement"];
  ASSERT_EQ(m.size(), 4u);
  EXPECT_DOUBLE_EQ(m[3][3].get<double>(), 1.0);
  const Mat4 t = r.registration.design_from_measurement.ToMatrix4();
  EXPECT_DOUBLE_EQ(m[0][3].get<double>(), t(0, 3));
  EXPECT_DOUBLE_EQ(j["deviation"]["rms_um"].get<double>(), r.deviation.rms_um);
  // The mean-sphere deviation is the measured minus the fitted design column, exactly.
  size_t powered = 0;
  for (size_t i = 0; i < r.power.mean_sphere_deviation_dpt.size(); ++i)
    if (std::isfinite(r.power.mean_sphere_deviation_dpt[i])) {
      ++powered;
      EXPECT_EQ(r.power.mean_sphere_deviation_dpt[i],
                r.power.measured_mean_sphere_dpt[i] - r.power.design_fitted_mean_sphere_dpt[i]);
      EXPECT_TRUE(std::isfinite(r.power.design_fitted_cylinder_dpt[i]));
    }
  EXPECT_GT(powered, c.truth.centres.size() / 2);
  std::ifstream csv(out / "deviations.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header.rfind("index,source_line,x_measured_mm", 0), 0u);
  EXPECT_NE(header.find(",design_fitted_mean_sphere_dpt,design_fitted_cylinder_dpt"),
            std::string::npos);
  size_t lines = 0;
  for (std::string line; std::getline(csv, line);) ++lines;
  EXPECT_EQ(lines, c.truth.centres.size());
}

// Issue 12: a verdict is a promise. Part of a lens, every criterion off, or a unit read wrongly
// never passes.
fs::path WriteSubset(const Case& c, const std::string& name, const std::string& header,
                     const std::function<bool(const Vec2& design_xy)>& keep) {
  PointSet subset;
  for (size_t i = 0; i < c.truth.centres.size(); ++i) {
    const Vec3 design = c.truth.design_from_measurement * c.truth.centres.points[i];
    if (keep(design.head<2>())) subset.points.push_back(c.truth.centres.points[i]);
  }
  const fs::path path = c.dir / name;
  metrology::WriteXyz(subset, path, header, 17);
  return path;
}

TEST(Check, OnlyTheCentreOrHalfTheLensIsIndeterminateWithItsCoverage) {
  const Case& c = PalCase();
  CheckOptions o = OptionsFor(c);
  o.registration.depth_buffer_stage = false;
  o.measured_path = WriteSubset(c, "centre.xyz", "qc test", [](const Vec2& p) { return p.norm() < 5; });
  const CheckResult centre = RunCheck(o);
  EXPECT_EQ(centre.verdict, Verdict::kIndeterminate) << centre.reason;
  EXPECT_NE(centre.reason.find("cover"), std::string::npos) << centre.reason;
  EXPECT_LT(centre.coverage.fraction, 0.05);
  // --aperture-mm larger than what was measured is not "all points".
  o.aperture_mm = 60;
  const CheckResult wide = RunCheck(o);
  EXPECT_EQ(wide.verdict, Verdict::kIndeterminate) << wide.reason;
  EXPECT_FALSE(wide.coverage.sufficient);
  o.aperture_mm = 0;
  o.measured_path = WriteSubset(c, "half.xyz", "qc test\naperture_mm=60", [](const Vec2& p) { return p.y() > 0; });
  const CheckResult half = RunCheck(o);
  EXPECT_EQ(half.verdict, Verdict::kIndeterminate) << half.reason;
  // Half a lens registers where it fits best, so its covered fraction of the aperture is at most
  // about half (it may slide); either way it is not the lens.
  EXPECT_LT(half.coverage.fraction, 0.55);
  EXPECT_FALSE(half.coverage.sufficient);
  EXPECT_EQ(ExitCode(half), 1);
  // The whole lens covers its aperture and passes.
  o.measured_path = c.measured;
  const CheckResult whole = RunCheck(o);
  EXPECT_EQ(whole.verdict, Verdict::kPass) << whole.reason;
  EXPECT_GT(whole.coverage.fraction, 0.99);
  EXPECT_EQ(whole.coverage.aperture_mm, 60.0);
}

TEST(Check, EveryToleranceOffIsIndeterminateNeverPass) {
  const Case& c = PalCase();
  CheckOptions o = OptionsFor(c);
  o.registration.depth_buffer_stage = false;
  o.tolerances = Tolerances{kUnset, kUnset, kUnset, kUnset};
  const CheckResult r = RunCheck(o);
  EXPECT_EQ(r.verdict, Verdict::kIndeterminate);
  EXPECT_EQ(r.reason, "no criterion enabled");
}

TEST(Check, AMillimetreFileReadAsMicrometresIsAnErrorNamingUnits) {
  const Case& c = PalCase();
  CheckOptions o = OptionsFor(c);
  o.registration.depth_buffer_stage = false;
  o.units = metrology::LengthUnit::kMicrometre;
  const CheckResult r = RunCheck(o);
  EXPECT_EQ(r.verdict, Verdict::kError);
  EXPECT_NE(r.reason.find("check --units"), std::string::npos) << r.reason;
  EXPECT_TRUE(std::isnan(r.deviation.pv_um));
  const fs::path out = testing::ScratchDir();
  WriteCheckOutputs(r, out);
  std::ifstream in(out / "result.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_TRUE(j["deviation"]["pv_um"].is_null());
  EXPECT_TRUE(j["deviation"]["rms_um"].is_null());
}

TEST(Check, ASmallApertureIsJudgedOverItsPointsNotCalledAMismatch) {
  const Case& c = PalCase();
  CheckOptions o = OptionsFor(c);
  o.registration.depth_buffer_stage = false;
  o.aperture_mm = 5;
  const CheckResult r = RunCheck(o);
  EXPECT_NE(r.verdict, Verdict::kError) << r.reason;
  EXPECT_EQ(r.reason.find("does not match"), std::string::npos) << r.reason;
  EXPECT_LT(r.points_used, 30u);
}

// Issue 13: with the fixture known, a toric made with its axis 4 degrees off is judged on its
// axis (ANSI Z80.1: +-3 deg at 1.25 D); holding rz turns the same error into a form failure.
TEST(Check, AFixtureJudgesTheAxisAndHoldingRzMakesItAFormError) {
  const fs::path dir = lensqc::testing::ScratchRoot() / "qc-fixture";
  fs::remove_all(dir);
  fs::create_directories(dir);
  nurbs::SampleDesignSpec spec;
  spec.kind = nurbs::SampleDesignKind::kToric;
  spec.radius_x_mm = 80;
  spec.radius_y_mm = 100;
  const auto surface = nurbs::MakeSampleDesign(spec);
  metrology::MeasurementSpec m;
  m.raster_step_mm = 1.0;
  m.aperture_diameter_mm = 60;
  m.probe_radius_mm = 1.0;
  m.noise_sigma_um = 0.3;
  m.measurement_from_design = Rigid3d::FromAxisAngle(Vec3::UnitZ(), 4.0 * M_PI / 180, Vec3::Zero());
  m.seed = 21;
  const metrology::SyntheticMeasurement truth = metrology::GenerateMeasurement(*surface, m);
  nurbs::WriteDesign(*surface, dir / "design.step");
  metrology::WriteXyz(truth.centres, dir / "measured.xyz", "fixture test\naperture_mm=60", 17);
  std::ofstream(dir / "fixture.json")
      << R"({"design_from_machine": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]})";
  CheckOptions o;
  o.design_path = dir / "design.step";
  o.measured_path = dir / "measured.xyz";
  o.probe_radius_mm = 1.0;
  o.registration.depth_buffer_stage = false;
  o.fixture_path = dir / "fixture.json";
  const CheckResult free = RunCheck(o);
  ASSERT_NE(free.verdict, Verdict::kError) << free.reason;
  ASSERT_TRUE(free.lens_placement);
  EXPECT_NEAR(std::abs(free.lens_placement->axis_error_deg.value), 4.0, 0.05);
  EXPECT_LT(free.deviation.rms_um, 1.0);  // the form is fine...
  EXPECT_EQ(free.verdict, Verdict::kFail) << free.reason;  // ...the axis is not
  bool axis_failed = false;
  for (const Criterion& c : free.criteria) axis_failed |= c.name == "axis_deg" && c.verdict == Verdict::kFail;
  EXPECT_TRUE(axis_failed) << free.reason;
  o.hold = "rz";
  const CheckResult held = RunCheck(o);
  ASSERT_NE(held.verdict, Verdict::kError) << held.reason;
  EXPECT_GT(held.deviation.rms_um, 10.0);
  EXPECT_NEAR(held.lens_placement->axis_error_deg.value, 0.0, 1e-6);
  EXPECT_EQ(held.verdict, Verdict::kFail);
  // Without a fixture --hold is refused.
  o.fixture_path.clear();
  EXPECT_EQ(RunCheck(o).verdict, Verdict::kError);
}

// Issue 13: a probe radius forgotten on the command line is named with the radius that fits.
TEST(Check, AForgottenProbeRadiusIsNamedWithTheRadiusTheCentresFit) {
  const Case& c = PalCase();
  CheckOptions o = OptionsFor(c);
  o.registration.depth_buffer_stage = false;
  o.probe_radius_mm = 0;
  const CheckResult r = RunCheck(o);
  ASSERT_TRUE(r.probe_radius_fit);
  EXPECT_NEAR(r.probe_radius_fit->radius_mm, 1.0, 0.01);
  bool warned = false;
  for (const std::string& w : r.warnings) warned |= w.find("check --probe-radius") != std::string::npos;
  EXPECT_TRUE(warned);
}

TEST(ToleranceFile, ReadsOverridesAndRejectsUnknownFields) {
  const fs::path dir = testing::ScratchDir();
  {
    std::ofstream(dir / "t.json") << R"({"pv_um": 4, "rms_um": null, "uncertainty_um": 0.5})";
  }
  const ToleranceFile t = ReadToleranceFile(dir / "t.json", Tolerances{});
  EXPECT_EQ(t.tolerances.pv_um, 4.0);
  EXPECT_TRUE(std::isnan(t.tolerances.rms_um));
  EXPECT_EQ(t.tolerances.mean_sphere_dpt, Tolerances{}.mean_sphere_dpt);
  EXPECT_EQ(t.uncertainty_um, 0.5);
  { std::ofstream(dir / "bad.json") << R"({"pv": 4})"; }
  EXPECT_THROW(ReadToleranceFile(dir / "bad.json", Tolerances{}), InvalidInputError);
  { std::ofstream(dir / "neg.json") << R"({"pv_um": -1})"; }
  EXPECT_THROW(ReadToleranceFile(dir / "neg.json", Tolerances{}), InvalidInputError);
  { std::ofstream(dir / "broken.json") << "{\n\"pv_um\": \n"; }
  EXPECT_THROW(ReadToleranceFile(dir / "broken.json", Tolerances{}), InvalidInputError);
  EXPECT_THROW(ReadToleranceFile(dir / "missing.json", Tolerances{}), IoError);
}

}  // namespace
}  // namespace lensqc::qc
