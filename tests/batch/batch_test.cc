// The batch runner: manifest parsing with line-numbered errors, safe lens ids, the history
// database, and small batches (a toric design shared by 8 lenses, one with a defect, two with
// broken measurement files) run end to end: counts, skip on rerun, --force, an interrupted batch
// resumed without redoing or losing a lens, and results independent of the number of workers.
#include "qc/batch.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "core/log.h"
#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"
#include "reports/index_html.h"
#include "reports/page.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {
namespace fs = std::filesystem;

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
}

std::string ReadText(const fs::path& path) {
  std::ifstream in(path);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Expects ReadManifest to throw InvalidInputError whose message contains every part.
void ExpectManifestError(const std::string& text, const std::vector<std::string>& parts) {
  const fs::path dir = testing::ScratchDir();
  WriteText(dir / "manifest.csv", text);
  try {
    ReadManifest(dir / "manifest.csv");
    ADD_FAILURE() << "no error for:\n" << text;
  } catch (const InvalidInputError& e) {
    for (const std::string& p : parts)
      EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what() << " lacks " << p;
  }
}

TEST(LensId, SafeNamesOnly) {
  for (const char* ok : {"L1", "lens-0001", "A.b_c-9", "7"}) EXPECT_NO_THROW(ValidateLensId(ok));
  for (const char* bad : {"", ".", "..", "../x", "a/b", "a\\b", ".hidden", "-rf", "a b", "x:y",
                          "\xC3\xA9"})
    EXPECT_THROW(ValidateLensId(bad), InvalidInputError) << bad;
  EXPECT_THROW(ValidateLensId(std::string(65, 'a')), InvalidInputError);
}

TEST(Manifest, ParsesColumnsQuotesOverridesAndRelativePaths) {
  const fs::path dir = testing::ScratchDir();
  WriteText(dir / "m.csv",
            "# a comment\n"
            "lens_id,measured,design,probe_radius_mm,pv_um,face\n"
            "\n"
            "L1,meas/1.xyz,d.step,,,\n"
            "L2,\"with, comma.xyz\",/abs/d.iges,0.5,off,1\r\n");
  const std::vector<ManifestEntry> e = ReadManifest(dir / "m.csv");
  ASSERT_EQ(e.size(), 2u);
  EXPECT_EQ(e[0].lens_id, "L1");
  EXPECT_EQ(e[0].line, 4);
  EXPECT_EQ(e[0].measured, dir / "meas/1.xyz");
  EXPECT_EQ(e[0].design, dir / "d.step");
  EXPECT_TRUE(e[0].options.empty());  // empty cells take the defaults
  EXPECT_EQ(e[1].measured, dir / "with, comma.xyz");
  EXPECT_EQ(e[1].design, fs::path("/abs/d.iges"));
  EXPECT_EQ(e[1].options.at("probe_radius_mm"), "0.5");
  EXPECT_EQ(e[1].options.at("pv_um"), "off");
  EXPECT_EQ(e[1].options.at("face"), "1");
  CheckOptions defaults;
  defaults.probe_radius_mm = 1.0;
  const CheckOptions o = OptionsForEntry(e[1], defaults);
  EXPECT_DOUBLE_EQ(o.probe_radius_mm, 0.5);
  EXPECT_TRUE(std::isnan(o.tolerances.pv_um));
  EXPECT_EQ(o.face, 1);
  EXPECT_DOUBLE_EQ(OptionsForEntry(e[0], defaults).probe_radius_mm, 1.0);
  EXPECT_EQ(o.lens_id, "L2");
}

TEST(Manifest, ErrorsNameTheLine) {
  ExpectManifestError("lens_id,design,measured,colour\nL1,d,m,red\n", {":1:", "unknown column 'colour'"});
  ExpectManifestError("lens_id,design\nL1,d\n", {":1:", "missing required column 'measured'"});
  ExpectManifestError("lens_id,design,measured\nL1,d,m\n\nL1,d,m2\n", {":4:", "duplicate lens id 'L1'", "line 2"});
  ExpectManifestError("lens_id,design,measured\nl1,d,m\nL1,d,m2\n", {":3:", "duplicate"});
  ExpectManifestError("lens_id,design,measured\n../etc,d,m\n", {":2:", "not a safe folder name"});
  ExpectManifestError("lens_id,design,measured\na/b,d,m\n", {":2:", "'/'"});
  ExpectManifestError("lens_id,design,measured,index\nL1,d,m,1.5x\n", {":2:", "column index", "1.5x"});
  ExpectManifestError("lens_id,design,measured\nL1,d\n", {":2:", "2 fields"});
  ExpectManifestError("lens_id,design,measured\nL1,,m\n", {":2:", "empty 'design'"});
  ExpectManifestError("lens_id,design,measured\n", {"no lenses"});
  ExpectManifestError("lens_id,design,measured,face\nL1,d,m,-1\n", {":2:", "face"});
}

TEST(LensFolder, OneLensPerSubfolder) {
  const fs::path dir = testing::ScratchDir();
  fs::create_directories(dir / "B2");
  fs::create_directories(dir / "A1");
  fs::create_directories(dir / ".cache");
  WriteText(dir / "A1" / "design.iges", "x");
  WriteText(dir / "A1" / "measured.ply", "x");
  const std::vector<ManifestEntry> e = ReadLensFolder(dir);
  ASSERT_EQ(e.size(), 2u);
  EXPECT_EQ(e[0].lens_id, "A1");
  EXPECT_EQ(e[0].design, dir / "A1" / "design.iges");
  EXPECT_EQ(e[0].measured, dir / "A1" / "measured.ply");
  EXPECT_EQ(e[1].design, dir / "B2" / "design.step");  // missing: reported when checked
  WriteText(dir / "A1" / "design.step", "x");
  EXPECT_THROW(ReadLensFolder(dir), InvalidInputError);
  fs::create_directories(dir / "bad name");
  EXPECT_THROW(ReadLensFolder(dir), InvalidInputError);
}

TEST(History, RecordsFindsReplacesAndPersists) {
  const fs::path dir = testing::ScratchDir();
  HistoryRecord r;
  r.key = {"L1", "aa", "bb", "cc"};
  r.verdict = Verdict::kFail;
  r.reason = "pv_um 12 > 10";
  r.rms_um = 1.25;
  r.points_read = 100;
  r.output_dir = "/x/L1";
  {
    History h(dir / "h.sqlite");
    EXPECT_EQ(h.Count(), 0u);
    h.Record(r);
    HistoryRecord other = r;
    other.key.measured_sha256 = "dd";
    h.Record(other);
    EXPECT_EQ(h.Count(), 2u);
    r.verdict = Verdict::kPass;  // a forced re-check replaces its row
    h.Record(r);
    EXPECT_EQ(h.Count(), 2u);
  }
  History h(dir / "h.sqlite");
  const auto found = h.Find({"L1", "aa", "bb", "cc"});
  ASSERT_TRUE(found);
  EXPECT_EQ(found->verdict, Verdict::kPass);
  EXPECT_EQ(found->reason, "pv_um 12 > 10");
  EXPECT_DOUBLE_EQ(found->rms_um, 1.25);
  EXPECT_TRUE(std::isnan(found->pv_um));
  EXPECT_EQ(found->points_read, 100);
  EXPECT_FALSE(h.Find({"L1", "aa", "bb", "zz"}));
  EXPECT_EQ(h.All().size(), 2u);
  WriteText(dir / "not.sqlite", "this is not a database, just text that is long enough to fail");
  EXPECT_THROW(History(dir / "not.sqlite"), IoError);
}

// 8 lenses of one toric design on a coarse raster: 5 good, 1 with a bump, 2 broken files.
struct BatchCase {
  fs::path dir, manifest;
  std::vector<ManifestEntry> lenses;
};

const BatchCase& SmallBatch() {
  static const BatchCase c = [] {
    BatchCase k;
    // Per process: CTest runs the tests of this file as parallel processes.
    k.dir = fs::temp_directory_path() / "lensqc-tests" / Str("batch-case-", ::getpid());
    fs::remove_all(k.dir);
    fs::create_directories(k.dir / "in");
    nurbs::SampleDesignSpec spec;
    spec.kind = nurbs::SampleDesignKind::kToric;
    spec.blank_diameter_mm = 50;
    const auto surface = nurbs::MakeSampleDesign(spec);
    nurbs::WriteDesign(*surface, k.dir / "in" / "design.step");
    std::string manifest = "lens_id,design,measured\n";
    for (int i = 0; i < 6; ++i) {
      metrology::MeasurementSpec m;
      m.raster_step_mm = 1.5;
      m.aperture_diameter_mm = 40;
      m.probe_radius_mm = 1.0;
      m.noise_sigma_um = 0.3;
      m.seed = 11 + i;
      m.measurement_from_design = Rigid3d::FromAxisAngle(Vec3(0.2, -0.7, 0.4), (1.0 + i) * M_PI / 180,
                                                         Vec3(0.5 * i, -0.4, 0.8));
      if (i == 4) {  // a defect far beyond the 10 um PV tolerance
        m.bump_amplitude_um = 20;
        m.bump_centre_mm = Vec2(6, 4);
        m.bump_sigma_mm = 4;
      }
      const auto sm = metrology::GenerateMeasurement(*surface, m);
      metrology::WriteXyz(sm.centres, k.dir / "in" / Str("m", i, ".xyz"), "batch test", 15);
      manifest += Str("L", i, ",design.step,in/m", i, ".xyz\n");
    }
    WriteText(k.dir / "in" / "garbage.xyz", "1 2 3\nthis is not a point\n");
    manifest += "Lgarbage,design.step,in/garbage.xyz\nLmissing,design.step,in/missing.xyz\n";
    // The manifest sits in dir/, the files in dir/in/: the design path is written relative to
    // the manifest, so design.step must be found in dir/ too.
    fs::copy_file(k.dir / "in" / "design.step", k.dir / "design.step");
    k.manifest = k.dir / "manifest.csv";
    WriteText(k.manifest, manifest);
    k.lenses = ReadManifest(k.manifest);
    return k;
  }();
  return c;
}

BatchOptions Options(const fs::path& out, int jobs) {
  BatchOptions o;
  o.defaults.probe_radius_mm = 1.0;
  o.out_dir = out;
  o.jobs = jobs;
  return o;
}

std::map<std::string, HistoryRecord> ByLens(const BatchResult& b) {
  std::map<std::string, HistoryRecord> m;
  for (const BatchLensResult& l : b.lenses) m[l.lens_id] = l.record;
  return m;
}

TEST(Batch, RunsSkipsOnRerunAndForces) {
  const BatchCase& c = SmallBatch();
  const fs::path out = testing::ScratchDir();
  size_t calls = 0;
  const BatchResult b = RunBatch(c.lenses, Options(out, 2), [&](const BatchProgress& p) {
    ++calls;
    EXPECT_EQ(p.total, 8u);
    EXPECT_EQ(p.done, calls);
  });
  EXPECT_EQ(calls, 8u);
  EXPECT_EQ(b.checked, 8u);
  EXPECT_EQ(b.errors, 2u);
  EXPECT_EQ(b.fail, 1u);
  EXPECT_EQ(b.pass, 5u) << ReadText(b.summary_csv);
  EXPECT_EQ(b.designs_prepared, 1u);  // one design for all lenses
  EXPECT_EQ(b.ExitCode(), 2);
  const auto rows = ByLens(b);
  EXPECT_EQ(rows.at("L4").verdict, Verdict::kFail);
  EXPECT_NE(rows.at("Lgarbage").reason.find("garbage.xyz"), std::string::npos) << rows.at("Lgarbage").reason;
  EXPECT_NE(rows.at("Lmissing").reason.find("missing.xyz"), std::string::npos) << rows.at("Lmissing").reason;
  for (const BatchLensResult& l : b.lenses) {
    EXPECT_TRUE(fs::exists(l.output_dir / "result.json")) << l.lens_id;
    EXPECT_EQ(l.has_thumbnail, l.record.verdict != Verdict::kError) << l.lens_id;
  }
  EXPECT_TRUE(fs::exists(out / "lenses" / "L0" / "thumb.png"));
  EXPECT_EQ(History(out / "history.sqlite").Count(), 8u);
  const nlohmann::json summary = nlohmann::json::parse(ReadText(out / "summary.json"));
  EXPECT_EQ(summary["counts"]["error"], 2);
  EXPECT_EQ(summary["counts"]["fail"], 1);
  EXPECT_EQ(summary["lenses"].size(), 8u);
  const std::string html = ReadText(out / "index.html");
  EXPECT_NE(html.find("<table id=\"lenses\">"), std::string::npos);
  EXPECT_NE(html.find("lenses/L3/thumb.png"), std::string::npos);
  EXPECT_EQ(html.find("http"), std::string::npos);  // nothing external

  // Same inputs again: everything is recognised by its hashes and skipped, same verdicts.
  const BatchResult again = RunBatch(c.lenses, Options(out, 2));
  EXPECT_EQ(again.skipped, 8u);
  EXPECT_EQ(again.checked, 0u);
  EXPECT_EQ(again.fail, 1u);
  EXPECT_EQ(again.errors, 2u);
  EXPECT_EQ(again.pass, 5u);

  // --force checks them again; the history keeps one row per inputs and options.
  BatchOptions forced = Options(out, 2);
  forced.force = true;
  forced.common_scale = true;
  const BatchResult f = RunBatch(c.lenses, forced);
  EXPECT_EQ(f.checked, 8u);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 8u);

  // Other options are another check: a tighter tolerance is not skipped.
  BatchOptions tighter = Options(out, 2);
  tighter.defaults.tolerances.pv_um = 0.5;
  const BatchResult t = RunBatch(c.lenses, tighter);
  EXPECT_EQ(t.skipped, 0u);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 16u);
}

TEST(Batch, InterruptedBatchResumesWithoutRedoingAndResultsDoNotDependOnJobs) {
  const BatchCase& c = SmallBatch();
  const fs::path out = testing::ScratchDir();
  std::atomic<bool> stop{false};
  BatchOptions o = Options(out, 1);
  o.stop = &stop;
  const BatchResult first = RunBatch(c.lenses, o, [&](const BatchProgress& p) {
    if (p.done == 3) stop = true;
  });
  EXPECT_TRUE(first.stopped);
  EXPECT_EQ(first.checked, 3u);
  EXPECT_EQ(first.not_run, 5u);
  EXPECT_EQ(first.ExitCode(), 2);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 3u);
  // A killed run may leave temporaries; they must not disturb the resumed lens.
  fs::create_directories(out / "lenses" / "L5");
  WriteText(out / "lenses" / "L5" / ".tmp-999-report.png", "half");

  stop = false;
  const BatchResult second = RunBatch(c.lenses, Options(out, 2));
  EXPECT_FALSE(second.stopped);
  EXPECT_EQ(second.skipped, 3u);
  EXPECT_EQ(second.checked, 5u);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 8u);
  EXPECT_FALSE(fs::exists(out / "lenses" / "L5" / ".tmp-999-report.png"));
  for (size_t i = 0; i < 3; ++i) EXPECT_EQ(second.lenses[i].status, LensStatus::kSkipped);

  // One worker and two workers give the same figures for every lens.
  const BatchResult two = RunBatch(c.lenses, Options(testing::ScratchDir() / "two", 2));
  const auto a = ByLens(second), b = ByLens(two);
  for (const auto& [id, r] : a) {
    const HistoryRecord& s = b.at(id);
    EXPECT_EQ(r.verdict, s.verdict) << id;
    if (r.verdict == Verdict::kError) continue;
    EXPECT_DOUBLE_EQ(r.rms_um, s.rms_um) << id;
    EXPECT_DOUBLE_EQ(r.pv_um, s.pv_um) << id;
    EXPECT_DOUBLE_EQ(r.mean_sphere_p95_dpt, s.mean_sphere_p95_dpt) << id;
  }
}

TEST(Batch, PreparedDesignGivesTheSameCheckAsReadingTheFile) {
  const BatchCase& c = SmallBatch();
  CheckOptions o = OptionsForEntry(c.lenses[0], Options("", 1).defaults);
  const PreparedDesign p = PrepareDesign(o);
  ASSERT_TRUE(p.depth_levels);
  EXPECT_EQ(p.depth_levels->meshes.size(), o.registration.depth_buffer.chords_mm.size());
  EXPECT_EQ(p.sha256, Sha256File(o.design_path));
  const CheckResult shared = RunCheck(o, &p);
  const CheckResult own = RunCheck(o);
  ASSERT_NE(own.verdict, Verdict::kError) << own.reason;
  EXPECT_EQ(shared.verdict, own.verdict);
  EXPECT_DOUBLE_EQ(shared.deviation.rms_um, own.deviation.rms_um);
  EXPECT_TRUE(testing::PosesNear(shared.registration.design_from_measurement,
                                 own.registration.design_from_measurement, 1e-6, 1e-6));
}

TEST(Batch, PrecomputedLevelsOfOtherChordsAreRejected) {
  const BatchCase& c = SmallBatch();
  const nurbs::Design design = nurbs::ReadDesign(c.lenses[0].design);
  registration::LensRegistrationOptions o = DefaultCheckRegistration();
  registration::DesignLevels levels = registration::TessellateDesignLevels(
      *design.surface, o.depth_buffer);
  ASSERT_EQ(levels.meshes.size(), 3u);
  EXPECT_EQ(levels.chords_mm, o.depth_buffer.chords_mm);
  for (size_t k = 0; k < 3; ++k) EXPECT_LE(levels.achieved_chords_mm[k], levels.chords_mm[k] * 1.001);
  std::unique_ptr<render::EglContext> context;
  try {
    context = std::make_unique<render::EglContext>();
  } catch (const RenderError& e) {
    GTEST_SKIP() << "no EGL: " << e.what();
  }
  render::DepthRenderer renderer(*context);
  const PointSet points = metrology::ReadPointSet(c.lenses[0].measured);
  levels.chords_mm[1] = 0.02;
  EXPECT_THROW(registration::RegisterLens(*design.surface, points.points, o, &renderer, &levels),
               InvalidInputError);
}

TEST(Thumbnail, WritesTheMapAloneAtTheGivenSize) {
  const fs::path dir = testing::ScratchDir();
  Mesh mesh;
  mesh.vertices = {Vec3(-1, -1, 0), Vec3(1, -1, 0), Vec3(1, 1, 0), Vec3(-1, 1, 0)};
  mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
  reports::MapPanel p{"d", "um", &mesh, {-1, 0, 1, 0}, {-1, 1}, reports::Palette::kDiverging, 0, {}};
  reports::WriteMapThumbnailPng(p, 40, dir / "t.png");
  const std::string png = ReadText(dir / "t.png");
  ASSERT_GT(png.size(), 24u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  // IHDR width and height, big-endian, at bytes 16..23.
  auto be32 = [&](size_t at) {
    return (uint32_t(uint8_t(png[at])) << 24) | (uint32_t(uint8_t(png[at + 1])) << 16) |
           (uint32_t(uint8_t(png[at + 2])) << 8) | uint32_t(uint8_t(png[at + 3]));
  };
  EXPECT_EQ(be32(16), 40u);
  EXPECT_EQ(be32(20), 40u);
  p.values.pop_back();
  EXPECT_THROW(reports::WriteMapThumbnailPng(p, 40, dir / "u.png"), InvalidInputError);
}

TEST(IndexHtml, EscapesTextAndHasNoExternalResources) {
  EXPECT_EQ(reports::HtmlEscape("a<b>&\"c'"), "a&lt;b&gt;&amp;&quot;c&#39;");
  const fs::path dir = testing::ScratchDir();
  reports::IndexPage page;
  page.title = "t";
  reports::IndexRow row;
  row.lens_id = "L1";
  row.verdict = "fail";
  row.reason = "<script>alert(1)</script>";
  row.rms_um = std::numeric_limits<double>::quiet_NaN();
  page.rows.push_back(row);
  reports::WriteIndexHtml(page, dir / "index.html");
  const std::string html = ReadText(dir / "index.html");
  EXPECT_EQ(html.find("<script>alert"), std::string::npos);
  EXPECT_NE(html.find("<tr class=\"fail\">"), std::string::npos);
  EXPECT_EQ(html.find("src=\"http"), std::string::npos);
  EXPECT_EQ(html.find("href=\"http"), std::string::npos);
}

TEST(Batch, RejectsInvalidOptionsBeforeAnyLens) {
  const BatchCase& c = SmallBatch();
  const fs::path out = testing::ScratchDir();
  BatchOptions o = Options(out / "x", 1);
  o.defaults.probe_radius_mm = -1;
  EXPECT_THROW(RunBatch(c.lenses, o), InvalidInputError);
  EXPECT_FALSE(fs::exists(out / "x" / "history.sqlite"));
  o = Options(out / "y", 1);
  o.jobs = -2;
  EXPECT_THROW(RunBatch(c.lenses, o), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::qc
