// The station's hot folder (qc/plant/watch.h): how a file name maps to a lens and design (names are
// data: lens-id rules, hidden files, extensions), files moved aside with their reason and never
// over another, and a watch run end to end on a toric design: files there at the start, one
// renamed in while it runs (its writer's hidden temporary left alone), a good lens, a defect,
// garbage and an unmapped name, each reported once, the results in the history; with a manifest,
// the line naming the file gives the lens id, design and per-lens options.
#include "qc/plant/watch.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <algorithm>
#include <fstream>
#include <map>
#include <sstream>
#include <thread>

#include "core/errors.h"
#include "core/log.h"
#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "qc/plant/history.h"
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

TEST(WatchMapper, OneDesignTakesEveryMeasurementAndItsStemIsTheLensId) {
  const LensMapper mapper({}, {"/d/pal.step"});
  const LensMapper::Mapping m = mapper.Map("L0001.xyz", "/in");
  ASSERT_EQ(m.kind, LensMapper::Kind::kLens) << m.reason;
  EXPECT_EQ(m.entry.lens_id, "L0001");
  EXPECT_EQ(m.entry.design, fs::path("/d/pal.step"));
  EXPECT_EQ(m.entry.measured, fs::path("/in/L0001.xyz"));
  EXPECT_EQ(mapper.Map("a.PLY", "/in").kind, LensMapper::Kind::kLens);
  EXPECT_EQ(mapper.Map("a.csv", "/in").kind, LensMapper::Kind::kLens);
  // A writer's temporary (hidden) is left alone; it is taken when renamed to its real name.
  EXPECT_EQ(mapper.Map(".L0002.xyz.part", "/in").kind, LensMapper::Kind::kIgnore);
  EXPECT_EQ(mapper.Map("notes.txt", "/in").kind, LensMapper::Kind::kReject);
  // Names are data: the lens-id rules apply to the stem.
  for (const char* bad : {"a b.xyz", "-rf.xyz", "x:y.xyz", "\xC3\xA9.xyz", "\n.xyz"}) {
    const LensMapper::Mapping r = mapper.Map(bad, "/in");
    EXPECT_EQ(r.kind, LensMapper::Kind::kReject) << PrintableName(bad);
    EXPECT_NE(r.reason.find("lens id"), std::string::npos) << r.reason;
  }
  EXPECT_EQ(mapper.Map(std::string(65, 'a') + ".xyz", "/in").kind, LensMapper::Kind::kReject);
}

TEST(WatchMapper, SeveralDesignsByTheLongestStemBeforeASeparator) {
  const LensMapper mapper({}, {"/d/sv.step", "/d/sv2.step", "/d/PAL.stp"});
  auto design_of = [&](const std::string& name) {
    const LensMapper::Mapping m = mapper.Map(name, "/in");
    return m.kind == LensMapper::Kind::kLens ? m.entry.design.filename().string() : "-";
  };
  EXPECT_EQ(design_of("sv-0001.xyz"), "sv.step");
  EXPECT_EQ(design_of("sv2_0001.xyz"), "sv2.step");
  EXPECT_EQ(design_of("sv.xyz"), "sv.step");
  EXPECT_EQ(design_of("pal-7.xyz"), "PAL.stp");  // ignoring case
  EXPECT_EQ(design_of("sv20001.xyz"), "-");      // no separator after the stem
  EXPECT_EQ(design_of("other-1.xyz"), "-");
  EXPECT_NE(mapper.Map("other-1.xyz", "/in").reason.find("sv, sv2, PAL"), std::string::npos);
  EXPECT_THROW(LensMapper({}, {"/a/x.step", "/b/X.iges"}), InvalidInputError);
  EXPECT_THROW(LensMapper({}, {}), InvalidInputError);
}

TEST(WatchMapper, ManifestByTheMeasurementsFileName) {
  ManifestEntry a{"LA", 2, "/m/d1.step", "/m/scans/a.xyz", {{"pv_um", "5"}}};
  ManifestEntry b{"LB", 3, "/m/d2.step", "/m/b.xyz", {}};
  const LensMapper mapper({a, b}, {});
  const LensMapper::Mapping m = mapper.Map("a.xyz", "/in");
  ASSERT_EQ(m.kind, LensMapper::Kind::kLens);
  EXPECT_EQ(m.entry.lens_id, "LA");
  EXPECT_EQ(m.entry.design, fs::path("/m/d1.step"));
  EXPECT_EQ(m.entry.measured, fs::path("/in/a.xyz"));  // the file that arrived, not the column's
  EXPECT_EQ(m.entry.options.at("pv_um"), "5");
  EXPECT_EQ(mapper.Map("c.xyz", "/in").kind, LensMapper::Kind::kReject);
  EXPECT_EQ(mapper.Designs().size(), 2u);
  ManifestEntry c{"LC", 4, "/m/d1.step", "/other/a.xyz", {}};
  try {
    LensMapper({a, c}, {});
    ADD_FAILURE() << "two lines naming a.xyz accepted";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("lines 2 and 4"), std::string::npos) << e.what();
  }
}

TEST(WatchMoveAside, KeepsTheNameNeverReplacesAndWritesTheReason) {
  const fs::path dir = testing::ScratchDir();
  WriteText(dir / "x.xyz", "first");
  const fs::path first = MoveAside(dir, "x.xyz", "bad format");
  EXPECT_EQ(first, dir / "rejected" / "x.xyz");
  EXPECT_EQ(ReadText(first), "first");
  EXPECT_FALSE(fs::exists(dir / "x.xyz"));
  const std::string reason = ReadText(dir / "rejected" / "x.xyz.reason.txt");
  EXPECT_NE(reason.find("file: x.xyz\n"), std::string::npos) << reason;
  EXPECT_NE(reason.find("reason: bad format\n"), std::string::npos) << reason;
  WriteText(dir / "x.xyz", "second");
  const fs::path second = MoveAside(dir, "x.xyz", "again");
  EXPECT_EQ(second, dir / "rejected" / "x.xyz~2");
  EXPECT_EQ(ReadText(first), "first");
  EXPECT_EQ(ReadText(second), "second");
  EXPECT_TRUE(MoveAside(dir, "gone.xyz", "vanished").empty());
  // A name with a newline and a byte that is not UTF-8 is moved as it is; the reason file
  // shows it escaped.
  const std::string odd = "a\nb\xff.xyz";
  WriteText(dir / odd, "odd");
  EXPECT_EQ(ReadText(MoveAside(dir, odd, "odd name")), "odd");
  EXPECT_NE(ReadText(dir / "rejected" / (odd + ".reason.txt")).find("file: a\\x0ab\\xff.xyz"),
            std::string::npos);
}

TEST(WatchOptions, RefusesOutputsInTheFolderAndInputsInIt) {
  const fs::path dir = testing::ScratchDir();
  fs::create_directories(dir / "in");
  WriteText(dir / "in" / "pal.step", "");
  WatchOptions o;
  o.dir = dir / "in";
  o.designs = {dir / "d.step"};
  o.out_dir = dir / "in" / "out";
  EXPECT_THROW(RunWatch(o), InvalidInputError);
  o.out_dir = dir / "out";
  o.db_path = dir / "in" / "h.sqlite";
  EXPECT_THROW(RunWatch(o), InvalidInputError);
  o.db_path.clear();
  o.designs = {dir / "in" / "pal.step"};
  EXPECT_THROW(RunWatch(o), InvalidInputError);
  o.designs = {dir / "d.step"};
  o.dir = dir / "out" / "lenses" / "x";
  fs::create_directories(o.dir);
  EXPECT_THROW(RunWatch(o), InvalidInputError);
  EXPECT_FALSE(fs::exists(dir / "out" / "history.sqlite"));
}

// A file found at the start that changed just now may still be being written: it waits until it
// has been quiet for settle_s, then is taken (here: rejected, it is not a measurement).
TEST(Watch, AFileJustChangedAtTheStartWaitsUntilQuiet) {
  const fs::path dir = testing::ScratchDir();
  fs::create_directories(dir / "in");
  WriteText(dir / "in" / "fresh.txt", "x");
  WatchOptions o;
  o.dir = dir / "in";
  o.designs = {dir / "d.step"};
  o.out_dir = dir / "out";
  o.settle_s = 1.0;
  o.defaults.registration.depth_buffer_stage = false;
  std::atomic<bool> stop{false};
  o.stop = &stop;
  std::vector<WatchFileResult> seen;
  RunWatch(o, [&](const WatchFileResult& r) {
    seen.push_back(r);
    stop = true;
  });
  ASSERT_EQ(seen.size(), 1u);
  EXPECT_EQ(seen[0].outcome, WatchOutcome::kRejected);
  // Not before it was quiet for settle_s (a lower bound, whatever the machine's speed).
  EXPECT_GE(seen[0].latency_s, 0.9);
  EXPECT_TRUE(fs::exists(dir / "in" / "rejected" / "fresh.txt"));
}

// A toric design and its measurements: a good lens and one with a 20 um bump.
void WriteToricLens(const fs::path& design, const fs::path& measured, int seed, bool bump) {
  nurbs::SampleDesignSpec spec;
  spec.kind = nurbs::SampleDesignKind::kToric;
  spec.blank_diameter_mm = 50;
  const auto surface = nurbs::MakeSampleDesign(spec);
  if (!design.empty()) nurbs::WriteDesign(*surface, design);
  metrology::MeasurementSpec m;
  m.raster_step_mm = 1.5;
  m.aperture_diameter_mm = 40;
  m.probe_radius_mm = 1.0;
  m.noise_sigma_um = 0.3;
  m.seed = seed;
  m.measurement_from_design =
      Rigid3d::FromAxisAngle(Vec3(0.2, -0.7, 0.4), 1.5 * M_PI / 180, Vec3(0.5, -0.4, 0.8));
  if (bump) {
    m.bump_amplitude_um = 20;
    m.bump_centre_mm = Vec2(6, 4);
    m.bump_sigma_mm = 4;
  }
  const auto sm = metrology::GenerateMeasurement(*surface, m);
  metrology::WriteXyz(sm.centres, measured, "watch test\naperture_mm=40", 15);
}

// Issue 27.8: a file written in four appends (each opened, appended to and closed) was checked
// after every close: three bogus indeterminate rows before its pass. A file closed in the
// folder is taken once its size and last change stayed the same for settle_s: once, whole.
TEST(Watch, AFileWrittenInSeveralAppendsIsCheckedOnceWhole) {
  const fs::path dir = testing::ScratchDir();
  const fs::path in = dir / "in", spare = dir / "spare";
  fs::create_directories(in);
  fs::create_directories(spare);
  WriteToricLens(dir / "toric.step", spare / "toric-1.xyz", 1, false);
  std::stringstream whole;
  whole << std::ifstream(spare / "toric-1.xyz").rdbuf();
  const std::string text = whole.str();
  WatchOptions o;
  o.dir = in;
  o.designs = {dir / "toric.step"};
  o.defaults.probe_radius_mm = 1.0;
  o.out_dir = dir / "out";
  o.settle_s = 1.0;
  std::atomic<bool> stop{false}, ready{false};
  o.stop = &stop;
  o.on_ready = [&](size_t, size_t) { ready = true; };
  std::vector<WatchFileResult> seen;
  std::thread watch([&] { RunWatch(o, [&](const WatchFileResult& r) { seen.push_back(r); }); });
  while (!ready) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  // Four appends at line ends, 0.2 s apart (each closed: an IN_CLOSE_WRITE each).
  size_t from = 0;
  for (int part = 1; part <= 4; ++part) {
    const size_t to = part == 4 ? text.size() : text.find('\n', text.size() * part / 4) + 1;
    std::ofstream(in / "toric-1.xyz", std::ios::app) << text.substr(from, to - from);
    from = to;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  for (int t = 0; t < 600 && seen.empty(); ++t)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // no second check follows
  stop = true;
  watch.join();
  ASSERT_EQ(seen.size(), 1u);
  EXPECT_EQ(seen[0].outcome, WatchOutcome::kChecked);
  EXPECT_EQ(seen[0].lens.record.verdict, Verdict::kPass) << seen[0].lens.record.reason;
  EXPECT_EQ(seen[0].lens.record.figures.Get("points_read"),
            seen[0].lens.record.figures.Get("points_used"));
  EXPECT_EQ(History(o.out_dir / "history.sqlite").Count(), 1u);
}

TEST(Watch, ChecksFilesThereAndArrivingOnceEachAndMovesTheBadOnesAside) {
  const fs::path dir = testing::ScratchDir();
  const fs::path in = dir / "in", out = dir / "out", spare = dir / "spare";
  fs::create_directories(in);
  fs::create_directories(spare);
  WriteToricLens(dir / "toric.step", in / "toric-1.xyz", 1, false);
  WriteToricLens({}, in / "toric-2.xyz", 2, true);
  WriteToricLens({}, spare / "toric-3.xyz", 3, false);
  WriteText(in / "toric-junk.xyz", "1 2 3\nthis is not a point\n");
  WriteText(in / "other-1.xyz", "1 2 3\n");
  fs::create_symlink(dir / "toric.step", in / "toric-link.xyz");

  WatchOptions o;
  o.dir = in;
  // A second design (never written): other-1.xyz maps to none of them.
  o.designs = {dir / "toric.step", dir / "sv.step"};
  o.defaults.probe_radius_mm = 1.0;
  o.out_dir = out;
  o.settle_s = 0;
  std::atomic<bool> stop{false};
  o.stop = &stop;
  std::map<std::string, std::vector<WatchFileResult>> seen;
  const WatchResult w = RunWatch(o, [&](const WatchFileResult& r) {
    seen[r.file_name].push_back(r);
    if (seen.size() == 5) {
      // While the watch runs: a writer's hidden temporary, closed, then renamed to its name.
      fs::copy_file(spare / "toric-3.xyz", in / ".toric-3.xyz.part");
      fs::rename(in / ".toric-3.xyz.part", in / "toric-3.xyz");
    }
    if (seen.size() == 6) stop = true;
  });
  ASSERT_EQ(seen.size(), 6u);
  for (const auto& [name, results] : seen) EXPECT_EQ(results.size(), 1u) << name;
  EXPECT_EQ(seen["toric-1.xyz"][0].lens.record.verdict, Verdict::kPass);
  // The 20 um bump makes the final fit oscillate along the torus (as in the batch's test): not a
  // pass, nor an error.
  EXPECT_NE(seen["toric-2.xyz"][0].lens.record.verdict, Verdict::kPass);
  EXPECT_NE(seen["toric-2.xyz"][0].lens.record.verdict, Verdict::kError);
  EXPECT_EQ(seen["toric-3.xyz"][0].lens.record.verdict, Verdict::kPass);
  EXPECT_EQ(seen["toric-3.xyz"][0].outcome, WatchOutcome::kChecked);
  for (const char* bad : {"toric-junk.xyz", "other-1.xyz", "toric-link.xyz"}) {
    EXPECT_EQ(seen[bad][0].outcome, WatchOutcome::kRejected) << bad;
    EXPECT_EQ(seen[bad][0].moved_to, in / "rejected" / bad);
    EXPECT_TRUE(fs::exists(in / "rejected" / (std::string(bad) + ".reason.txt"))) << bad;
    EXPECT_FALSE(fs::exists(fs::symlink_status(in / bad))) << bad;
  }
  EXPECT_TRUE(fs::is_symlink(in / "rejected" / "toric-link.xyz"));  // the link, not its target
  EXPECT_TRUE(fs::exists(dir / "toric.step"));
  EXPECT_EQ(w.checked, 3u);
  EXPECT_EQ(w.rejected, 3u);
  EXPECT_EQ(w.pass, 2u);
  EXPECT_EQ(w.fail + w.indeterminate, 1u);
  EXPECT_EQ(w.designs_prepared, 1u);
  // One row per lens checked, the garbage among them (verdict error); the unmapped name and
  // the link have none, only their line in rejects.csv.
  History h(out / "history.sqlite");
  std::map<std::string, Verdict> rows;
  for (const HistoryRecord& r : h.All()) rows[r.key.lens_id] = r.verdict;
  EXPECT_EQ(rows.size(), 4u);
  EXPECT_EQ(rows["toric-junk"], Verdict::kError);
  for (const char* lens : {"toric-1", "toric-2", "toric-3"})
    EXPECT_TRUE(fs::exists(out / "lenses" / lens / "result.json")) << lens;
  const std::string rejects = ReadText(out / "rejects.csv");
  EXPECT_EQ(std::count(rejects.begin(), rejects.end(), '\n'), 4) << rejects;
  // The checked files went to DIR/done (issue 33.4), the summary and the index are current: a
  // line per lens checked (the garbage one as could not be checked), as batch writes them.
  for (const char* lens : {"toric-1.xyz", "toric-2.xyz", "toric-3.xyz"}) {
    EXPECT_FALSE(fs::exists(in / lens)) << lens;
    EXPECT_TRUE(fs::exists(in / "done" / lens)) << lens;
    EXPECT_EQ(seen[lens][0].done_to, in / "done" / lens);
  }
  const std::string summary = ReadText(out / "summary.csv");
  EXPECT_EQ(std::count(summary.begin(), summary.end(), '\n'), 5) << summary;
  for (const char* lens : {"toric-1,", "toric-2,", "toric-3,", "toric-junk,"})
    EXPECT_NE(summary.find(std::string("\n") + lens), std::string::npos) << lens << summary;
  const std::string index = ReadText(out / "index.html");
  EXPECT_NE(index.find("lensqc watch in"), std::string::npos);
  EXPECT_NE(index.find("toric-3"), std::string::npos);
  EXPECT_TRUE(fs::exists(out / "lenses" / "toric-3" / "thumb.png"));

  // Started again with the same files arriving again: they are in the history already and
  // skipped, and go to done/ beside the first ones, never over them.
  for (const char* lens : {"toric-1.xyz", "toric-2.xyz", "toric-3.xyz"})
    fs::copy_file(in / "done" / lens, in / lens);
  stop = false;
  seen.clear();
  const WatchResult again = RunWatch(o, [&](const WatchFileResult& r) {
    seen[r.file_name].push_back(r);
    if (seen.size() == 3) stop = true;
  });
  EXPECT_EQ(again.skipped, 3u);
  EXPECT_EQ(again.checked, 0u);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 4u);
  for (const char* lens : {"toric-1.xyz", "toric-2.xyz", "toric-3.xyz"}) {
    EXPECT_TRUE(fs::exists(in / "done" / lens)) << lens;
    EXPECT_EQ(seen[lens][0].done_to, in / "done" / (std::string(lens) + "~2"));
  }
  const std::string summary_again = ReadText(out / "summary.csv");
  EXPECT_EQ(std::count(summary_again.begin(), summary_again.end(), '\n'), 4) << summary_again;
}

TEST(WatchMoveToDone, NeverReplacesAndAFailedMoveLeavesTheFile) {
  const fs::path dir = testing::ScratchDir();
  WriteText(dir / "a.xyz", "first");
  EXPECT_EQ(MoveWithoutReplacing(dir / "a.xyz", dir / "done", "a.xyz"), dir / "done" / "a.xyz");
  WriteText(dir / "a.xyz", "second");
  EXPECT_EQ(MoveWithoutReplacing(dir / "a.xyz", dir / "done", "a.xyz"), dir / "done" / "a.xyz~2");
  EXPECT_EQ(ReadText(dir / "done" / "a.xyz"), "first");
  EXPECT_EQ(ReadText(dir / "done" / "a.xyz~2"), "second");
  EXPECT_TRUE(MoveWithoutReplacing(dir / "gone.xyz", dir / "done", "gone.xyz").empty());
  // A done folder that cannot be made (a file is in its place): the file stays where it was.
  WriteText(dir / "b.xyz", "kept");
  WriteText(dir / "blocked", "");
  EXPECT_THROW(MoveWithoutReplacing(dir / "b.xyz", dir / "blocked" / "done", "b.xyz"), IoError);
  EXPECT_EQ(ReadText(dir / "b.xyz"), "kept");
  WatchOptions o;
  o.dir = dir;
  EXPECT_EQ(o.DoneDir(), dir / "done");
  o.done_dir = dir / "elsewhere";
  EXPECT_EQ(o.DoneDir(), dir / "elsewhere");
}

// With a manifest: the line naming the file gives the lens id, the design and that lens's own
// options (here a PV limit the good lens cannot meet).
TEST(Watch, ManifestLinesGiveLensIdDesignAndOptions) {
  const fs::path dir = testing::ScratchDir();
  fs::create_directories(dir / "in");
  WriteToricLens(dir / "toric.step", dir / "in" / "scan-17.xyz", 1, false);
  WriteToricLens({}, dir / "in" / "scan-18.xyz", 2, false);
  WriteText(dir / "m.csv",
            "lens_id,design,measured,pv_um\n"
            "JOB17-L,toric.step,elsewhere/scan-17.xyz,\n"
            "JOB18-R,toric.step,scan-18.xyz,0.5\n");
  WatchOptions o;
  o.dir = dir / "in";
  o.manifest = ReadManifest(dir / "m.csv");
  o.other_inputs = {{dir / "m.csv", "--manifest"}};
  o.defaults.probe_radius_mm = 1.0;
  o.out_dir = dir / "out";
  o.settle_s = 0;
  o.keep_measured = true;  // the files stay where they were measured
  std::atomic<bool> stop{false};
  o.stop = &stop;
  std::map<std::string, WatchFileResult> seen;
  size_t ready_designs = 0, ready_files = 0;
  o.on_ready = [&](size_t designs, size_t files) { ready_designs = designs, ready_files = files; };
  RunWatch(o, [&](const WatchFileResult& r) {
    seen[r.lens.lens_id] = r;
    if (seen.size() == 2) stop = true;
  });
  EXPECT_EQ(ready_designs, 1u);
  EXPECT_EQ(ready_files, 2u);
  ASSERT_EQ(seen.size(), 2u);
  EXPECT_EQ(seen["JOB17-L"].file_name, "scan-17.xyz");
  EXPECT_EQ(seen["JOB17-L"].lens.record.verdict, Verdict::kPass);
  EXPECT_EQ(seen["JOB18-R"].lens.record.verdict, Verdict::kFail);
  EXPECT_EQ(seen["JOB18-R"].lens.record.measured_path, (dir / "in" / "scan-18.xyz").string());
  EXPECT_TRUE(fs::exists(dir / "out" / "lenses" / "JOB18-R" / "report.png"));
  EXPECT_TRUE(fs::exists(dir / "in" / "scan-17.xyz"));
  EXPECT_TRUE(fs::exists(dir / "in" / "scan-18.xyz"));
  EXPECT_FALSE(fs::exists(dir / "in" / "done"));
  EXPECT_TRUE(seen["JOB18-R"].done_to.empty());
  // A done folder that is the watched folder is refused (the files would arrive again).
  o.keep_measured = false;
  o.done_dir = dir / "in";
  EXPECT_THROW(RunWatch(o), InvalidInputError);
  o.done_dir.clear();
  // The manifest may not lie in the watched folder.
  o.other_inputs = {{dir / "in" / "scan-18.xyz", "--manifest"}};
  EXPECT_THROW(RunWatch(o), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::qc
