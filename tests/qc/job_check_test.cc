// Issue 30 in the check: a DCS job file sets the job id, index and lens type (before every other
// source), records the prescription, and its frame trace, placed at the fitting position and grown
// by the edge margin, is the judged area. The fixture: a 70 mm spherical blank measured over a
// 50 mm disc (a check of the whole blank is indeterminate), and an elliptical frame trace of
// 40 x 30 mm that lies inside the measured disc at the PRP and half outside it when placed 15 mm
// to the side.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/errors.h"
#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "qc/check/check.h"
#include "qc/check/job_stage.h"
#include "qc/check/options.h"
#include "qc/plant/batch.h"
#include "qc/plant/watch.h"
#include "reports/page.h"
#include "test_util.h"

namespace lensqc::qc {
// Named, not anonymous: the unity build puts this file beside the other check tests.
namespace job_check {
namespace fs = std::filesystem;

constexpr double kA = 20.0, kB = 15.0;  // the trace's half axes, mm
constexpr int kTracePoints = 360;

// The ellipse's radii (0.01 mm) at equal angles, ten to an R record.
std::string TraceRecords(int count) {
  std::ostringstream s;
  s << "TRCFMT=1;" << count << ";E;B;F\n";
  for (int i = 0; i < kTracePoints; ++i) {
    const double t = 2 * M_PI * i / kTracePoints;
    const double r = kA * kB / std::hypot(kB * std::cos(t), kA * std::sin(t));
    s << (i % 10 == 0 ? "R=" : ";") << std::lround(r * 100) << (i % 10 == 9 ? "\n" : "");
  }
  return s.str();
}

std::string JobText(int trace_count = kTracePoints) {
  return "JOB=4711\r\nDO=B\r\nSPH=-2.00;-1.75\r\nCYL=-0.50;-0.25\r\nAX=90;85\r\n"
         "lind=1.600;1.600\r\nLTYPE=SV;SV\r\nLMATTYPE=PC;PC\r\nREQ=LMS\r\n" +
         TraceRecords(trace_count);
}

struct Lens {
  fs::path dir;
  CheckOptions options;  // the design, the measurement, no job yet
};

Lens WriteLens(const std::string& name, const std::string& job_text) {
  Lens lens;
  lens.dir = lensqc::testing::ScratchRoot() / ("job-check-" + name);
  fs::remove_all(lens.dir);
  fs::create_directories(lens.dir);
  const auto surface = nurbs::MakeSampleDesign(nurbs::SampleDesignSpec{});  // 70 mm sphere
  metrology::MeasurementSpec m;
  m.raster_step_mm = 1.0;
  m.aperture_diameter_mm = 50;
  m.probe_radius_mm = 1.0;
  m.noise_sigma_um = 0.1;
  const metrology::SyntheticMeasurement truth = metrology::GenerateMeasurement(*surface, m);
  nurbs::WriteDesign(*surface, lens.dir / "design.step");
  metrology::WriteXyz(truth.centres, lens.dir / "measured.xyz", "job check test", 17);
  std::ofstream(lens.dir / "job.dcs", std::ios::binary) << job_text;
  CheckOptions& o = lens.options;
  o.design_path = lens.dir / "design.step";
  o.measured_path = lens.dir / "measured.xyz";
  o.probe_radius_mm = 1.0;
  o.registration.depth_buffer_stage = false;
  return lens;
}

// The options as the command line makes them: the job first, then what is given after it.
CheckOptions WithJob(const Lens& lens, char eye) {
  CheckOptions o;
  ApplyJobFile(lens.dir / "job.dcs", eye, o);
  o.job_file = lens.dir / "job.dcs";  // the flags, applied after the job
  if (eye) o.eye = std::string(1, eye);
  o.design_path = lens.options.design_path;
  o.measured_path = lens.options.measured_path;
  o.probe_radius_mm = lens.options.probe_radius_mm;
  o.registration.depth_buffer_stage = false;
  return o;
}

const JobValue* ValueOf(const JobResult& job, const std::string& option) {
  for (const JobValue& v : job.values)
    if (v.option == option) return &v;
  return nullptr;
}

TEST(CheckJobFile, TheJobSetsTheOptionsAndIsRecorded) {
  const Lens lens = WriteLens("options", JobText());
  CheckOptions o = WithJob(lens, 'L');
  EXPECT_EQ(o.job, "4711");
  EXPECT_DOUBLE_EQ(o.refractive_index, 1.6);
  EXPECT_EQ(o.lens_type, LensType::kSingleVision);
  EXPECT_EQ(o.eye, "L");
  o.job = "override";  // a later source (the command line) wins over the job
  const CheckResult r = RunCheck(o);
  ASSERT_NE(r.verdict, Verdict::kError) << r.reason;
  ASSERT_TRUE(r.job);
  EXPECT_EQ(r.job->eye, 'L');
  EXPECT_EQ(r.job->job_id, "4711");
  ASSERT_TRUE(ValueOf(*r.job, "job"));
  EXPECT_FALSE(ValueOf(*r.job, "job")->kept);
  ASSERT_TRUE(ValueOf(*r.job, "refractive_index"));
  EXPECT_TRUE(ValueOf(*r.job, "refractive_index")->kept);
  EXPECT_EQ(ValueOf(*r.job, "refractive_index")->label, "lind");  // as written
  EXPECT_EQ(ValueOf(*r.job, "refractive_index")->line, 6);
  EXPECT_DOUBLE_EQ(r.options.refractive_index, 1.6);
  EXPECT_NE(r.refractive_index_source.find("job.dcs's lind (line 6)"), std::string::npos)
      << r.refractive_index_source;
  // The left eye's prescription, recorded, not judged (no other surface), with a note.
  ASSERT_TRUE(r.job->prescription);
  EXPECT_EQ(FormatPrescription(*r.job->prescription), "-1.75 -0.25 85");
  EXPECT_FALSE(r.job->prescription_used);
  EXPECT_FALSE(r.lens_power);
  bool noted = false;
  for (const std::string& n : r.job->notes) noted |= n.find("not judged") != std::string::npos;
  EXPECT_TRUE(noted);
  // The labels lensqc does not use, kept raw.
  EXPECT_EQ(r.job->unused_labels, 2u);
  ASSERT_EQ(r.job->unused.size(), 2u);
  EXPECT_EQ(r.job->unused[0].label, "LMATTYPE");
  EXPECT_EQ(r.job->unused[0].value, "PC;PC");
  const nlohmann::json j = JobJson(*r.job);
  EXPECT_EQ(j["unused_records"][1]["label"], "REQ");
  EXPECT_EQ(j["prescription"], "-1.75 -0.25 85");
  EXPECT_EQ(j["from_job"].size(), 3u);
}

TEST(CheckJobFile, AMeasurementCoveringTheOutlineButNotTheBlankGetsAVerdict) {
  const Lens lens = WriteLens("covered", JobText());
  const CheckResult blank = RunCheck(lens.options);
  EXPECT_EQ(blank.verdict, Verdict::kIndeterminate) << blank.reason;  // 50 of 70 mm measured
  const CheckResult r = RunCheck(WithJob(lens, 'R'));
  ASSERT_EQ(r.verdict, Verdict::kPass) << r.reason;
  ASSERT_TRUE(r.job && r.job->outline);
  // The ellipse grown by 1 mm radially: area pi (a + 1)(b + 1) to within the polygon's error.
  EXPECT_NEAR(r.job->outline_area_mm2, M_PI * (kA + 1) * (kB + 1), 0.01 * M_PI * kA * kB);
  EXPECT_GE(r.job->covered_fraction, 0.99);
  EXPECT_EQ(r.coverage.fraction, r.job->covered_fraction);
  EXPECT_EQ(r.job->fitting_source, "the PRP");
  // The statistics judge the outline only: no used point outside it.
  size_t outside = 0;
  for (size_t i = 0; i < r.field.size(); ++i)
    outside += r.field.Used(i) && !r.job->outline->Contains(r.field.surface_design[i].head<2>());
  EXPECT_EQ(outside, 0u);
  EXPECT_GT(r.outside_aperture, 0u);  // the measured disc beyond the outline
}

TEST(CheckJobFile, AMeasurementMissingPartOfTheOutlineDoesNotPass) {
  const Lens lens = WriteLens("missed", JobText());
  CheckOptions o = WithJob(lens, 'R');
  o.fitting_mm = {15, 0};  // the outline reaches 36 mm from the axis; the points 25 mm
  const CheckResult r = RunCheck(o);
  EXPECT_NE(r.verdict, Verdict::kPass);
  EXPECT_EQ(r.verdict, Verdict::kIndeterminate) << r.reason;
  ASSERT_TRUE(r.job && r.job->outline);
  EXPECT_LT(r.job->covered_fraction, 0.9);
  EXPECT_NE(r.reason.find("edged lens"), std::string::npos) << r.reason;
  EXPECT_EQ(r.job->fitting_source, "--fitting-mm");
}

TEST(CheckJobFile, ATraceCountThatDisagreesIsAnErrorNamingFileLineAndLabel) {
  const Lens lens = WriteLens("count", JobText(kTracePoints + 2));
  try {
    WithJob(lens, 'R');
    FAIL() << "accepted";
  } catch (const InvalidInputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("job.dcs:10: TRCFMT"), std::string::npos) << what;
  }
  // The check itself reports it as an error result (a batch's row, an options file).
  CheckOptions o = lens.options;
  o.job_file = lens.dir / "job.dcs";
  o.eye = "R";
  const CheckResult r = RunCheck(o);
  EXPECT_EQ(r.verdict, Verdict::kError);
  EXPECT_NE(r.reason.find("job.dcs:10: TRCFMT"), std::string::npos) << r.reason;
}

TEST(CheckJobFile, AnEyeWithoutItsValueAndAnOutOfRangeIndexAreErrors) {
  const Lens lens = WriteLens("eye", "JOB=1\nDO=B\nSPH=?;-1.00\n");
  try {
    WithJob(lens, 'R');
    FAIL() << "accepted";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("job.dcs:3: SPH"), std::string::npos) << e.what();
  }
  EXPECT_NO_THROW(WithJob(lens, 'L'));
  const Lens bad = WriteLens("index", "JOB=1\nDO=R\nLIND=2.5\n");
  EXPECT_THROW(WithJob(bad, 0), InvalidInputError);
  // A 100 MB job file (sparse) is refused by its size before a byte is read, in the check too.
  std::filesystem::resize_file(bad.dir / "job.dcs", 100ull << 20);
  EXPECT_THROW(WithJob(bad, 'R'), IoError);
  CheckOptions o = bad.options;
  o.job_file = bad.dir / "job.dcs";
  EXPECT_EQ(RunCheck(o).verdict, Verdict::kError);
  EXPECT_EQ(EyeLetter("L"), 'L');
  EXPECT_EQ(EyeLetter("do"), 0);
  EXPECT_THROW(EyeLetter("X"), InvalidInputError);
}

TEST(CheckJobFile, AManifestCellFillsWhatTheCommandLeftAtItsDefaults) {
  const Lens lens = WriteLens("manifest", JobText());
  ManifestEntry e;
  e.lens_id = "L1";
  e.design = lens.options.design_path;
  e.measured = lens.options.measured_path;
  e.options = {{"job_file", (lens.dir / "job.dcs").string()}, {"eye", "L"}};
  CheckOptions base;  // the command line: an index given, the lens type left at its default
  base.refractive_index = 1.5;
  const CheckOptions o = OptionsForEntry(e, base);
  EXPECT_EQ(o.job, "4711");                  // from the job
  EXPECT_DOUBLE_EQ(o.refractive_index, 1.5);  // the command line's, not the job's 1.6
  EXPECT_EQ(o.eye, "L");
  EXPECT_EQ(o.job_file, lens.dir / "job.dcs");
  e.options["eye"] = "X";
  EXPECT_THROW(OptionsForEntry(e, base), InvalidInputError);
  // The history key follows the job file's content: an edited job is checked again.
  const std::string before = OptionsForHistory(o);
  std::ofstream(lens.dir / "job.dcs", std::ios::app) << "REM=edited\n";
  EXPECT_NE(OptionsForHistory(o), before);
  EXPECT_EQ(OptionsForHistory(o), OptionsForHistory(o));
}

TEST(CheckJobFile, WatchTakesTheJobFileBesideAMeasurement) {
  const Lens lens = WriteLens("watch", JobText());
  const LensMapper mapper({}, {lens.options.design_path});
  fs::copy_file(lens.options.measured_path, lens.dir / "L7.xyz");
  EXPECT_TRUE(mapper.Map("L7.xyz", lens.dir).entry.options.empty());  // no L7.dcs yet
  fs::copy_file(lens.dir / "job.dcs", lens.dir / "L7.dcs");
  const LensMapper::Mapping m = mapper.Map("L7.xyz", lens.dir);
  ASSERT_EQ(m.kind, LensMapper::Kind::kLens) << m.reason;
  EXPECT_EQ(m.entry.options.at("job_file"), (lens.dir / "L7.dcs").string());
  EXPECT_EQ(mapper.Map("L7.dcs", lens.dir).kind, LensMapper::Kind::kIgnore);  // never a lens
  EXPECT_EQ(mapper.Map("L7.DCS", lens.dir).kind, LensMapper::Kind::kIgnore);
  // One job file for both eyes: "4711.dcs" beside "4711-L.xyz" and "4711_r.xyz", read for the
  // eye the name ends in.
  fs::copy_file(lens.dir / "job.dcs", lens.dir / "4711.dcs");
  fs::copy_file(lens.options.measured_path, lens.dir / "4711-L.xyz");
  fs::copy_file(lens.options.measured_path, lens.dir / "4711_r.xyz");
  const LensMapper::Mapping left = mapper.Map("4711-L.xyz", lens.dir);
  EXPECT_EQ(left.entry.options.at("job_file"), (lens.dir / "4711.dcs").string());
  EXPECT_EQ(left.entry.options.at("eye"), "L");
  EXPECT_EQ(mapper.Map("4711_r.xyz", lens.dir).entry.options.at("eye"), "R");
  EXPECT_EQ(OptionsForEntry(left.entry, CheckOptions{}).eye, "L");
}

// Every map draws the outline: a blue line over the map (and none without an outline).
int OutlinePixels(const reports::Page& page) {
  const reports::Image img = reports::RenderPage(page);
  int n = 0;
  for (size_t i = 0; i + 2 < img.rgb.size(); i += 3)
    n += img.rgb[i] < 20 && img.rgb[i + 1] < 60 && img.rgb[i + 2] > 110;
  return n;
}

TEST(CheckJobFile, MapsDrawTheOutline) {
  Mesh mesh;
  constexpr int kN = 20;
  for (int j = 0; j <= kN; ++j)
    for (int i = 0; i <= kN; ++i) mesh.vertices.emplace_back(-30 + 3.0 * i, -30 + 3.0 * j, 0.0);
  for (int j = 0; j < kN; ++j)
    for (int i = 0; i < kN; ++i) {
      const uint32_t a = j * (kN + 1) + i;
      mesh.triangles.push_back({a, a + 1, a + kN + 2});
      mesh.triangles.push_back({a, a + kN + 2, a + kN + 1});
    }
  reports::Page page;
  page.columns = 1;
  reports::MapPanel map{"flat", "um", &mesh, std::vector<double>(mesh.NumVertices(), 0.0),
                        {-1, 1}, reports::Palette::kViridis, 0, {}, {}};
  page.panels.push_back(map);
  EXPECT_EQ(OutlinePixels(page), 0);
  map.outline_mm = {{-20, -15}, {20, -15}, {20, 15}, {-20, 15}};
  page.panels[0] = map;
  EXPECT_GT(OutlinePixels(page), 500);  // 140 mm of line at about 7 px per mm, 2 px wide
}

}  // namespace job_check
}  // namespace lensqc::qc
