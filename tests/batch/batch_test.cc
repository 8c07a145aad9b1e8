// The batch runner: manifest parsing with line-numbered errors, safe lens ids, the history
// database, and small batches (a toric design shared by 8 lenses, one with a defect, two with
// broken measurement files) run end to end: counts, skip on rerun, --force, an interrupted batch
// resumed without redoing or losing a lens, and results independent of the number of workers.
#include "qc/plant/batch.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <map>
#include <sstream>
#include <thread>
#include <tuple>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "core/log.h"
#include "metrology/point_set_io.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/design.h"
#include "nurbs/sample_designs.h"
#include "qc/plant/history_backend.h"
#include "reports/index_html.h"
#include "reports/page.h"
#include "qc/check/verdict_text.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {
namespace fs = std::filesystem;

void WriteText(const fs::path& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
}

using testing::Occurrences;
using testing::ReadText;

// A process id that belongs to no running process: a child that exited and was reaped.
long DeadPid() {
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  int status = 0;
  ::waitpid(child, &status, 0);
  return child;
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
  // STEP is taken before IGES beside it; two of one format, or two measurements, are ambiguous.
  WriteText(dir / "A1" / "design.step", "x");
  const LogLevel level = GetLogLevel();
  SetLogLevel(LogLevel::kWarning);
  ::testing::internal::CaptureStderr();
  EXPECT_EQ(ReadLensFolder(dir)[0].design, dir / "A1" / "design.step");
  const std::string warning = ::testing::internal::GetCapturedStderr();
  SetLogLevel(level);
  // The warning states the rule, as docs/batch.md does.
  EXPECT_NE(warning.find("design.step and design.iges both present: using design.step (STEP "
                         "before IGES: it states its length unit and carries the exact B-rep)"),
            std::string::npos)
      << warning;
  WriteText(dir / "A1" / "design.stp", "x");
  EXPECT_THROW(ReadLensFolder(dir), InvalidInputError);
  fs::remove(dir / "A1" / "design.stp");
  WriteText(dir / "A1" / "measured.xyz", "x");
  EXPECT_THROW(ReadLensFolder(dir), InvalidInputError);
  fs::remove(dir / "A1" / "measured.xyz");
  fs::create_directories(dir / "bad name");
  EXPECT_THROW(ReadLensFolder(dir), InvalidInputError);
}

TEST(History, AppendsEveryCheckFindsTheLatestAndPersists) {
  const fs::path dir = testing::ScratchDir();
  HistoryRecord r;
  r.key = {"L1", "aa", "bb", "cc"};
  r.verdict = Verdict::kFail;
  r.reason = "pv_um 12 > 10";
  r.figures.Set("rms_um", 1.25);
  r.figures.Set("points_read", 100);
  r.output_dir = "/x/L1";
  r.lensqc_version = "9.9.9";
  long long first = 0, third = 0;
  {
    History h(dir / "h.sqlite");
    EXPECT_EQ(h.Count(), 0u);
    first = h.Record(r);
    HistoryRecord other = r;
    other.key.measured_sha256 = "dd";
    other.output_dir = "/y/L1";
    h.Record(other);
    EXPECT_EQ(h.Count(), 2u);
    r.verdict = Verdict::kPass;  // a forced re-check is a row of its own
    third = h.Record(r);
    EXPECT_EQ(h.Count(), 3u);
  }
  EXPECT_LT(first, third);
  History h(dir / "h.sqlite");
  const auto found = h.Find({"L1", "aa", "bb", "cc"});
  ASSERT_TRUE(found);
  EXPECT_EQ(found->row_id, third);  // the latest of the key
  EXPECT_EQ(found->verdict, Verdict::kPass);
  EXPECT_EQ(found->reason, "pv_um 12 > 10");
  EXPECT_DOUBLE_EQ(found->figures.Get("rms_um"), 1.25);
  EXPECT_TRUE(std::isnan(found->figures.Get("pv_um")));
  EXPECT_EQ(found->figures.Get("points_read"), 100);
  EXPECT_EQ(found->lensqc_version, "9.9.9");
  EXPECT_FALSE(h.Find({"L1", "aa", "bb", "zz"}));
  const auto in_x = h.LatestInFolder("/x/L1");
  ASSERT_TRUE(in_x);
  EXPECT_EQ(in_x->row_id, third);
  EXPECT_EQ(h.LatestInFolder("/y/L1")->key.measured_sha256, "dd");
  EXPECT_FALSE(h.LatestInFolder("/z/L1"));
  const std::vector<HistoryRecord> all = h.All();
  ASSERT_EQ(all.size(), 3u);
  EXPECT_EQ(all[0].verdict, Verdict::kFail);
  EXPECT_EQ(all[2].verdict, Verdict::kPass);
  WriteText(dir / "not.sqlite", "this is not a database, just text that is long enough to fail");
  EXPECT_THROW(History(dir / "not.sqlite"), IoError);
}

// A version 1 database as lensqc 0.1 wrote it: rows unique on the key.
void WriteVersion1Database(const fs::path& path) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  const char* sql = R"sql(
CREATE TABLE checks (
  id INTEGER PRIMARY KEY, lens_id TEXT NOT NULL, started_utc TEXT NOT NULL,
  finished_utc TEXT NOT NULL, design_path TEXT NOT NULL, design_sha256 TEXT NOT NULL,
  measured_path TEXT NOT NULL, measured_sha256 TEXT NOT NULL, options_json TEXT NOT NULL,
  options_sha256 TEXT NOT NULL, verdict TEXT NOT NULL, reason TEXT NOT NULL,
  rms_um REAL, pv_um REAL, min_um REAL, max_um REAL, mean_sphere_p95_dpt REAL,
  cylinder_p95_dpt REAL, points_read INTEGER NOT NULL, points_used INTEGER NOT NULL,
  outliers INTEGER NOT NULL, check_seconds REAL NOT NULL, output_dir TEXT NOT NULL,
  UNIQUE (lens_id, design_sha256, measured_sha256, options_sha256));
INSERT INTO checks VALUES (3, 'L1', 't0', 't1', '/d.step', 'aa', '/m1.xyz', 'b1', '{}', 'cc',
  'pass', 'all criteria met', 1.5, 6.0, -3.0, 3.0, 0.01, 0.02, 100, 98, 2, 1.25, '/o/L1');
INSERT INTO checks VALUES (7, 'L2', 't0', 't1', '/d.step', 'aa', '/m2.xyz', 'b2', '{}', 'cc',
  'error', 'm2.xyz: empty file', NULL, NULL, NULL, NULL, NULL, NULL, 0, 0, 0, 0.5, '/o/L2');
PRAGMA user_version=1;
)sql";
  char* message = nullptr;
  ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, &message), SQLITE_OK) << message;
  sqlite3_close(db);
}

TEST(History, Version1DatabaseMigratesWithEveryRowKept) {
  const fs::path dir = testing::ScratchDir();
  WriteVersion1Database(dir / "h.sqlite");
  {
    History h(dir / "h.sqlite");
    const std::vector<HistoryRecord> rows = h.All();
    ASSERT_EQ(rows.size(), 2u);
    EXPECT_EQ(rows[0].row_id, 3);
    EXPECT_EQ(rows[0].key, (HistoryKey{"L1", "aa", "b1", "cc"}));
    EXPECT_EQ(rows[0].verdict, Verdict::kPass);
    EXPECT_DOUBLE_EQ(rows[0].figures.Get("pv_um"), 6.0);
    EXPECT_EQ(rows[0].figures.Get("points_used"), 98);
    EXPECT_EQ(rows[0].output_dir, "/o/L1");
    EXPECT_EQ(rows[0].lensqc_version, "");
    EXPECT_EQ(rows[1].row_id, 7);
    EXPECT_EQ(rows[1].reason, "m2.xyz: empty file");
    EXPECT_TRUE(std::isnan(rows[1].figures.Get("rms_um")));
    // The same key again is a row of its own now (version 1 would have replaced row 3).
    HistoryRecord again = rows[0];
    again.verdict = Verdict::kFail;
    EXPECT_GT(h.Record(again), 7);
    EXPECT_EQ(h.Count(), 3u);
  }
  History reopened(dir / "h.sqlite");  // the current version now: opened as it is
  EXPECT_EQ(reopened.Count(), 3u);
  EXPECT_EQ(reopened.Find({"L1", "aa", "b1", "cc"})->verdict, Verdict::kFail);
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "h.sqlite").c_str(), &db), SQLITE_OK);
  sqlite3_stmt* st = nullptr;
  sqlite3_prepare_v2(db, "PRAGMA user_version", -1, &st, nullptr);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int(st, 0), history_internal::kSchemaVersion);
  sqlite3_finalize(st);
  sqlite3_close(db);
}

int UserVersion(const fs::path& path) {
  sqlite3* db = nullptr;
  if (sqlite3_open(path.c_str(), &db) != SQLITE_OK) return -1;
  sqlite3_stmt* st = nullptr;
  sqlite3_prepare_v2(db, "PRAGMA user_version", -1, &st, nullptr);
  const int v = sqlite3_step(st) == SQLITE_ROW ? sqlite3_column_int(st, 0) : -1;
  sqlite3_finalize(st);
  sqlite3_close(db);
  return v;
}

// A version 3 database exactly as the code before schema 4 created it (its table and indexes),
// with two rows: the one a station upgrading to who-and-where opens.
void WriteVersion3Database(const fs::path& path) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  const char* sql = R"sql(
PRAGMA journal_mode=WAL;
CREATE TABLE checks (
  id INTEGER PRIMARY KEY, lens_id TEXT NOT NULL, started_utc TEXT NOT NULL,
  finished_utc TEXT NOT NULL, design_path TEXT NOT NULL, design_sha256 TEXT NOT NULL,
  measured_path TEXT NOT NULL, measured_sha256 TEXT NOT NULL, options_json TEXT NOT NULL,
  options_sha256 TEXT NOT NULL, verdict TEXT NOT NULL, reason TEXT NOT NULL,
  rms_um REAL, pv_um REAL, min_um REAL, max_um REAL, mean_sphere_p95_dpt REAL,
  cylinder_p95_dpt REAL, points_read INTEGER NOT NULL, points_used INTEGER NOT NULL,
  outliers INTEGER NOT NULL, check_seconds REAL NOT NULL, output_dir TEXT NOT NULL,
  lensqc_version TEXT NOT NULL DEFAULT '', figures_json TEXT NOT NULL DEFAULT '{}');
CREATE INDEX checks_key ON checks (lens_id, design_sha256, measured_sha256, options_sha256);
CREATE INDEX checks_folder ON checks (output_dir);
INSERT INTO checks VALUES (5, 'L1', 't0', 't1', '/d.step', 'aa', '/m1.xyz', 'b1', '{}', 'cc',
  'pass', 'all criteria met', 1.5, 6.0, -3.0, 3.0, 0.01, 0.02, 100, 98, 2, 1.25, '/o/L1',
  '0.3.0', '{"zernike_defocus_um":0.5}');
INSERT INTO checks VALUES (9, 'L2', 't0', 't1', '/d.step', 'aa', '/m2.xyz', 'b2', '{}', 'cc',
  'error', 'm2.xyz: empty file', NULL, NULL, NULL, NULL, NULL, NULL, 0, 0, 0, 0.5, '/o/L2',
  '0.3.0', '{}');
PRAGMA user_version=3;
)sql";
  char* message = nullptr;
  ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, &message), SQLITE_OK) << message;
  sqlite3_close(db);
}

TEST(History, Version3DatabaseGainsWhoAndWhereWithEveryRowKept) {
  const fs::path dir = testing::ScratchDir();
  WriteVersion3Database(dir / "h.sqlite");
  ASSERT_EQ(UserVersion(dir / "h.sqlite"), 3);
  {
    History h(dir / "h.sqlite");
    const std::vector<HistoryRecord> rows = h.All();
    ASSERT_EQ(rows.size(), 2u);
    EXPECT_EQ(rows[0].row_id, 5);
    EXPECT_EQ(rows[0].key, (HistoryKey{"L1", "aa", "b1", "cc"}));
    EXPECT_DOUBLE_EQ(rows[0].figures.Get("pv_um"), 6.0);
    EXPECT_EQ(rows[0].lensqc_version, "0.3.0");
    EXPECT_EQ(rows[0].figures_json, R"({"zernike_defocus_um":0.5})");
    EXPECT_EQ(rows[0].station, "");
    EXPECT_EQ(rows[0].operator_name, "");
    EXPECT_EQ(rows[1].row_id, 9);
    EXPECT_EQ(rows[1].reason, "m2.xyz: empty file");
    EXPECT_TRUE(std::isnan(rows[1].figures.Get("rms_um")));
    HistoryRecord next = rows[0];
    next.station = "Station A";
    next.operator_name = "Jörg";
    next.job = "J-2026-0042";
    next.generator = "HSC-3";
    EXPECT_GT(h.Record(next), 9);
  }
  EXPECT_EQ(UserVersion(dir / "h.sqlite"), history_internal::kSchemaVersion);
  History reopened(dir / "h.sqlite");
  const std::vector<HistoryRecord> rows = reopened.All();
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[0].row_id, 5);  // the old rows kept with their ids
  EXPECT_EQ(rows[1].row_id, 9);
  EXPECT_EQ(rows[2].station, "Station A");
  EXPECT_EQ(rows[2].operator_name, "Jörg");
  EXPECT_EQ(rows[2].job, "J-2026-0042");
  EXPECT_EQ(rows[2].generator, "HSC-3");
  EXPECT_EQ(rows[2].lensqc_version, "0.3.0");
  EXPECT_EQ(reopened.Find({"L1", "aa", "b1", "cc"})->station, "Station A");
}

TEST(History, LocationsAreSqlitePathsOrPostgresUrlsShownWithoutPassword) {
  EXPECT_FALSE(IsDatabaseUrl("/var/lib/lensqc/history.sqlite"));
  EXPECT_FALSE(IsDatabaseUrl("postgresql.sqlite"));
  EXPECT_TRUE(IsDatabaseUrl("postgresql://qc@db:5432/lab"));
  EXPECT_TRUE(IsDatabaseUrl("postgres://qc@db/lab"));
  EXPECT_EQ(MaskedLocation("/x/h.sqlite"), "/x/h.sqlite");
  EXPECT_EQ(MaskedLocation("postgresql://qc@db:5432/lab?sslmode=require"),
            "postgresql://***@db:5432/lab?sslmode=require");
  EXPECT_EQ(MaskedLocation("postgresql://qc:s3cr%40t@db:5432/lab?sslmode=verify-full"),
            "postgresql://***@db:5432/lab?sslmode=verify-full");
  EXPECT_EQ(MaskedLocation("postgres://qc:pw@db/lab?password=other&sslmode=require"),
            "postgres://***@db/lab?password=***&sslmode=require");
  EXPECT_EQ(MaskedLocation("postgresql:///lab?host=/tmp&password=pw"),
            "postgresql:///lab?host=/tmp&password=***");
  // The password is never in the message of a history that cannot be opened.
  try {
    History h("postgresql://qc:Sup3rSecret@127.0.0.1:1/lab?connect_timeout=2");
    ADD_FAILURE() << "no error";
  } catch (const IoError& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.find("Sup3rSecret"), std::string::npos) << m;
    EXPECT_NE(m.find("postgresql://***@127.0.0.1:1/lab"), std::string::npos) << m;
  }
}

TEST(History, Version2DatabaseGainsTheFiguresColumnWithEveryRowKept) {
  const fs::path dir = testing::ScratchDir();
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir / "h.sqlite").c_str(), &db), SQLITE_OK);
  const char* sql = R"sql(
CREATE TABLE checks (
  id INTEGER PRIMARY KEY, lens_id TEXT NOT NULL, started_utc TEXT NOT NULL,
  finished_utc TEXT NOT NULL, design_path TEXT NOT NULL, design_sha256 TEXT NOT NULL,
  measured_path TEXT NOT NULL, measured_sha256 TEXT NOT NULL, options_json TEXT NOT NULL,
  options_sha256 TEXT NOT NULL, verdict TEXT NOT NULL, reason TEXT NOT NULL,
  rms_um REAL, pv_um REAL, min_um REAL, max_um REAL, mean_sphere_p95_dpt REAL,
  cylinder_p95_dpt REAL, points_read INTEGER NOT NULL, points_used INTEGER NOT NULL,
  outliers INTEGER NOT NULL, check_seconds REAL NOT NULL, output_dir TEXT NOT NULL,
  lensqc_version TEXT NOT NULL DEFAULT '');
INSERT INTO checks VALUES (4, 'L1', 't0', 't1', '/d.step', 'aa', '/m1.xyz', 'b1', '{}', 'cc',
  'pass', 'all criteria met', 1.5, 6.0, -3.0, 3.0, 0.01, 0.02, 100, 98, 2, 1.25, '/o/L1', '0.1.0');
PRAGMA user_version=2;
)sql";
  char* message = nullptr;
  ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, &message), SQLITE_OK) << message;
  sqlite3_close(db);
  History h(dir / "h.sqlite");
  const std::vector<HistoryRecord> rows = h.All();
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].row_id, 4);
  EXPECT_EQ(rows[0].lensqc_version, "0.1.0");
  EXPECT_EQ(rows[0].figures_json, "{}");
  HistoryRecord next = rows[0];
  next.figures_json = R"({"zernike_defocus_um":0.25})";
  h.Record(next);
  EXPECT_EQ(h.All().back().figures_json, R"({"zernike_defocus_um":0.25})");
}

// A version 4 database as the code before the figures table (issue 28) made it: version 3's
// table with the who-and-where columns added, the order of a version 4 table it created anew.
// Its figure columns are in another order than the table's (the code wrote and read them by
// position). It opens without migration, reads by name and appends.
TEST(History, Version4DatabaseOfTheEarlierColumnOrderReadsAndAppendsByName) {
  const fs::path dir = testing::ScratchDir();
  WriteVersion3Database(dir / "h.sqlite");
  sqlite3* db4 = nullptr;
  // What the code before did to it on opening (its migration to version 4).
  ASSERT_EQ(sqlite3_open((dir / "h.sqlite").c_str(), &db4), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db4,
                         "ALTER TABLE checks ADD COLUMN station TEXT NOT NULL DEFAULT '';"
                         "ALTER TABLE checks ADD COLUMN operator_name TEXT NOT NULL DEFAULT '';"
                         "ALTER TABLE checks ADD COLUMN job TEXT NOT NULL DEFAULT '';"
                         "ALTER TABLE checks ADD COLUMN generator TEXT NOT NULL DEFAULT '';"
                         "UPDATE checks SET station = 'S1', generator = 'G1' WHERE id = 5;"
                         "PRAGMA user_version=4;",
                         nullptr, nullptr, nullptr),
            SQLITE_OK)
      << sqlite3_errmsg(db4);
  sqlite3_close(db4);
  {
    History h(dir / "h.sqlite");
    const std::vector<HistoryRecord> rows = h.All();
    ASSERT_EQ(rows.size(), 2u);
    const FigureValues& f = rows[0].figures;
    EXPECT_EQ(f.Get("rms_um"), 1.5);
    EXPECT_EQ(f.Get("pv_um"), 6.0);
    EXPECT_EQ(f.Get("min_um"), -3.0);
    EXPECT_EQ(f.Get("max_um"), 3.0);
    EXPECT_EQ(f.Get(FiguresOffered(kInTrend)[2]->name), 0.01);  // mean sphere dev. P95
    EXPECT_EQ(f.Get("cylinder_p95_dpt"), 0.02);
    EXPECT_EQ(f.Get("points_read"), 100);
    EXPECT_EQ(f.Get("points_used"), 98);
    EXPECT_EQ(f.Get("outliers"), 2);
    EXPECT_EQ(f.Get("check_seconds"), 1.25);
    EXPECT_EQ(rows[0].station, "S1");
    EXPECT_EQ(rows[0].generator, "G1");
    HistoryRecord next = rows[0];
    next.figures.Set("outliers", 7);
    next.figures.Set("pv_um", std::numeric_limits<double>::quiet_NaN());
    EXPECT_TRUE(std::isnan(rows[1].figures.Get("rms_um")));  // the error row: NULL
    EXPECT_EQ(rows[1].figures.Get("check_seconds"), 0.5);
    EXPECT_GT(h.Record(next), 9);
  }
  EXPECT_EQ(UserVersion(dir / "h.sqlite"), history_internal::kSchemaVersion);
  const std::vector<HistoryRecord> rows = History(dir / "h.sqlite").All();
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows[2].figures.Get("outliers"), 7);
  EXPECT_EQ(rows[2].figures.Get("points_used"), 98);
  EXPECT_TRUE(std::isnan(rows[2].figures.Get("pv_um")));
  EXPECT_EQ(rows[2].figures.Get("rms_um"), 1.5);
  EXPECT_EQ(rows[2].station, "S1");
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
    k.dir = lensqc::testing::ScratchRoot() / "batch-case";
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
      metrology::WriteXyz(sm.centres, k.dir / "in" / Str("m", i, ".xyz"), "batch test\naperture_mm=40", 15);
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
  // L4's 20 um bump on a toric makes the final least-squares fit oscillate along the torus's
  // nearly undetermined direction: it fails when the fit converges and is indeterminate
  // ("registration did not converge") when it does not; it never passes.
  EXPECT_EQ(b.fail + b.indeterminate, 1u);
  EXPECT_EQ(b.pass, 5u) << ReadText(b.summary_csv);
  EXPECT_EQ(b.designs_prepared, 1u);  // one design for all lenses
  EXPECT_EQ(b.ExitCode(), 2);
  const auto rows = ByLens(b);
  EXPECT_NE(rows.at("L4").verdict, Verdict::kPass);
  EXPECT_NE(rows.at("L4").verdict, Verdict::kError);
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
  EXPECT_EQ(summary["counts"]["fail"].get<int>() + summary["counts"]["indeterminate"].get<int>(), 1);
  EXPECT_EQ(summary["lenses"].size(), 8u);
  const std::string html = ReadText(out / "index.html");
  EXPECT_NE(html.find("<table id=\"lenses\">"), std::string::npos);
  EXPECT_NE(html.find("lenses/L3/thumb.png"), std::string::npos);
  EXPECT_EQ(html.find("http"), std::string::npos);  // nothing external

  // Same inputs again: everything is recognised by its hashes and skipped, same verdicts.
  const BatchResult again = RunBatch(c.lenses, Options(out, 2));
  EXPECT_EQ(again.skipped, 8u);
  EXPECT_EQ(again.checked, 0u);
  EXPECT_EQ(again.fail + again.indeterminate, 1u);
  EXPECT_EQ(again.errors, 2u);
  EXPECT_EQ(again.pass, 5u);

  // --force checks them again; every check is a row (the history is append-only).
  BatchOptions forced = Options(out, 2);
  forced.force = true;
  forced.per_lens_scale = true;
  const BatchResult f = RunBatch(c.lenses, forced);
  EXPECT_EQ(f.checked, 8u);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 16u);

  // Other options are another check: a tighter tolerance is not skipped.
  BatchOptions tighter = Options(out, 2);
  tighter.defaults.tolerances.pv_um = 0.5;
  const BatchResult t = RunBatch(c.lenses, tighter);
  EXPECT_EQ(t.skipped, 0u);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 24u);
  // Back to the first options: the folders now hold the tighter check, so the lenses are checked
  // again rather than shown with outputs of another check.
  const BatchResult back = RunBatch(c.lenses, Options(out, 2));
  EXPECT_EQ(back.checked, 8u);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 32u);
  const std::vector<HistoryRecord> all = History(out / "history.sqlite").All();
  for (size_t i = 1; i < all.size(); ++i) EXPECT_LT(all[i - 1].row_id, all[i].row_id);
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
  const long dead = DeadPid();
  fs::create_directories(out / "lenses" / "L5");
  WriteText(out / "lenses" / "L5" / Str(".tmp-", dead, "-report.png"), "half");
  WriteText(out / "lenses" / "L5" / Str(".lensqc.tmp-", dead, "-3-deviations.csv"), "half");
  WriteText(out / Str(".lensqc.tmp-", dead, "-0-summary.csv"), "half");
  WriteText(out / "lenses" / "L0" / Str(".lensqc.tmp-", dead, "-9-thumb.png"), "half");  // skipped

  stop = false;
  const BatchResult second = RunBatch(c.lenses, Options(out, 2));
  EXPECT_FALSE(second.stopped);
  EXPECT_EQ(second.skipped, 3u);
  EXPECT_EQ(second.checked, 5u);
  EXPECT_EQ(History(out / "history.sqlite").Count(), 8u);
  EXPECT_FALSE(fs::exists(out / "lenses" / "L5" / Str(".tmp-", dead, "-report.png")));
  EXPECT_FALSE(fs::exists(out / "lenses" / "L5" / Str(".lensqc.tmp-", dead, "-3-deviations.csv")));
  EXPECT_FALSE(fs::exists(out / Str(".lensqc.tmp-", dead, "-0-summary.csv")));
  EXPECT_FALSE(fs::exists(out / "lenses" / "L0" / Str(".lensqc.tmp-", dead, "-9-thumb.png")));
  for (size_t i = 0; i < 3; ++i) EXPECT_EQ(second.lenses[i].status, LensStatus::kSkipped);

  // One worker and two workers give the same figures for every lens.
  const BatchResult two = RunBatch(c.lenses, Options(testing::ScratchDir() / "two", 2));
  const auto a = ByLens(second), b = ByLens(two);
  for (const auto& [id, r] : a) {
    const HistoryRecord& s = b.at(id);
    EXPECT_EQ(r.verdict, s.verdict) << id;
    if (r.verdict == Verdict::kError) continue;
    for (const FigureSpec* f : FiguresOffered(kInSummary)) {
      if (f->name == "check_seconds") continue;  // the time differs, every figure of the lens not
      EXPECT_DOUBLE_EQ(r.figures.Get(f->name), s.figures.Get(f->name)) << id << " " << f->name;
    }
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
  const PointSet points = metrology::ReadPointSet(c.lenses[0].measured);
  levels.chords_mm[1] = 0.02;
  // (No EGL renderer needed: without one the CPU draws the levels' images.)
  EXPECT_THROW(registration::RegisterLens(*design.surface, points.points, o, nullptr, &levels),
               InvalidInputError);
}

TEST(Thumbnail, WritesTheMapAloneAtTheGivenSize) {
  const fs::path dir = testing::ScratchDir();
  Mesh mesh;
  mesh.vertices = {Vec3(-1, -1, 0), Vec3(1, -1, 0), Vec3(1, 1, 0), Vec3(-1, 1, 0)};
  mesh.triangles = {{0, 1, 2}, {0, 2, 3}};
  reports::MapPanel p{"d", "um", &mesh, {-1, 0, 1, 0}, {-1, 1}, reports::Palette::kDiverging, 0, {}, {}};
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
  row.verdict = Verdict::kFail;
  row.reason_lines = {"<script>alert(1)</script>"};
  page.figure_columns = {{"RMS (\u00b5m)", 3}};
  row.figures = {std::numeric_limits<double>::quiet_NaN()};
  page.rows.push_back(row);
  reports::WriteIndexHtml(page, dir / "index.html");
  const std::string html = ReadText(dir / "index.html");
  EXPECT_EQ(html.find("<script>alert"), std::string::npos);
  EXPECT_NE(html.find("<tr class=\"fail\" data-id=\"L1\">"), std::string::npos);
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

// Two lenses of the small batch that pass: enough for the history key and stale-output cases.
std::vector<ManifestEntry> TwoGoodLenses() {
  const BatchCase& c = SmallBatch();
  return {c.lenses[0], c.lenses[1]};
}

TEST(HistoryKey, CoversTheVersionAndEveryOptionUnlessOlderResultsAreReused) {
  const fs::path out = testing::ScratchDir();
  const std::vector<ManifestEntry> lenses = TwoGoodLenses();
  const BatchResult first = RunBatch(lenses, Options(out, 2));
  ASSERT_EQ(first.checked, 2u);
  EXPECT_EQ(RunBatch(lenses, Options(out, 2)).skipped, 2u);

  // An upgrade (another version string) re-checks: its figures may differ.
  BatchOptions upgraded = Options(out, 2);
  upgraded.lensqc_version = "99.0.0-test";
  const BatchResult u = RunBatch(lenses, upgraded);
  EXPECT_EQ(u.checked, 2u);
  EXPECT_EQ(u.lenses[0].record.lensqc_version, "99.0.0-test");
  EXPECT_EQ(RunBatch(lenses, upgraded).skipped, 2u);

  // Another registration option (not in result.json's options until the options table lands)
  // re-checks too.
  BatchOptions other = upgraded;
  other.defaults.registration.exact.max_iterations = 49;
  EXPECT_EQ(RunBatch(lenses, other).checked, 2u);
  EXPECT_NE(OptionsForHistory(other.defaults), OptionsForHistory(upgraded.defaults));
  EXPECT_NE(OptionsForHistory(other.defaults).find("\"exact_max_iterations\":49"), std::string::npos);
  EXPECT_NE(OptionsHash("1", "{}"), OptionsHash("2", "{}"));

  // A lab that keeps older results asks for it: skipped whatever the version and options, and
  // the summaries say so.
  BatchOptions reuse = Options(out, 2);
  reuse.reuse_older_results = true;
  const BatchResult r = RunBatch(lenses, reuse);
  EXPECT_EQ(r.skipped, 2u);
  EXPECT_EQ(r.checked, 0u);
  EXPECT_TRUE(r.lenses[0].older_result);
  EXPECT_EQ(r.lenses[0].record.lensqc_version, "99.0.0-test");
  const nlohmann::json summary = nlohmann::json::parse(ReadText(out / "summary.json"));
  EXPECT_EQ(summary["reuse_older_results"], true);
  EXPECT_EQ(summary["lenses"][0]["status"], "skipped (older result reused)");
  EXPECT_EQ(summary["lenses"][0]["lensqc_version"], "99.0.0-test");
  EXPECT_NE(ReadText(out / "summary.csv").find("L0,skipped (older result reused),pass"),
            std::string::npos)
      << ReadText(out / "summary.csv");
  // Without the option the same run re-checks.
  EXPECT_EQ(RunBatch(lenses, Options(out, 2)).checked, 2u);
}

TEST(HistoryKey, AFileAnOptionNamesIsPartOfTheKeyByItsContents) {
  const fs::path dir = lensqc::testing::ScratchRoot() / "key";
  fs::create_directories(dir);
  const fs::path fixture = dir / "fixture.json";
  std::ofstream(fixture) << "{\"a\": 1}";
  CheckOptions o;
  o.fixture_path = fixture;
  const std::string before = OptionsForHistory(o);
  std::ofstream(fixture) << "{\"a\": 2}";  // the same path, other contents
  const std::string after = OptionsForHistory(o);
  EXPECT_NE(before, after);
  EXPECT_NE(after.find("\"fixture_sha256\""), std::string::npos) << after;
  // No file named: no hash entry.
  EXPECT_EQ(OptionsForHistory(CheckOptions{}).find("_sha256"), std::string::npos);
  fs::remove_all(dir);
}

TEST(HistoryKey, WhoAndWhereAreRecordedButNotPartOfTheKey) {
  CheckOptions a;
  CheckOptions b = a;
  b.station = "B";
  b.operator_name = "Ann";
  b.job = "J-7";
  b.generator = "G-1";
  EXPECT_EQ(OptionsForHistory(a), OptionsForHistory(b));
  EXPECT_EQ(OptionsForHistory(b).find("\"station\""), std::string::npos);
  EXPECT_EQ(OptionsForHistory(b).find("Ann"), std::string::npos);
  // result.json's options carry them.
  const nlohmann::json j = nlohmann::json::parse(CheckOptionsJson(b));
  EXPECT_EQ(j["station"], "B");
  EXPECT_EQ(j["operator"], "Ann");
  EXPECT_EQ(j["job"], "J-7");
  EXPECT_EQ(j["generator"], "G-1");

  // A batch stores them (batch defaults, a manifest cell overriding one lens) in the history,
  // summary.csv, summary.json and result.json; the same lenses from another station are skipped.
  const fs::path out = testing::ScratchDir();
  std::vector<ManifestEntry> lenses = TwoGoodLenses();
  lenses[1].options["station"] = "B2";
  BatchOptions o = Options(out, 2);
  o.defaults.station = "A";
  o.defaults.operator_name = "Ann, \"QC\"";
  o.defaults.job = "J-7";
  o.defaults.generator = "G-1";
  ASSERT_EQ(RunBatch(lenses, o).checked, 2u);
  const std::vector<HistoryRecord> rows = History(out / "history.sqlite").All();
  ASSERT_EQ(rows.size(), 2u);
  std::map<std::string, HistoryRecord> by_lens;
  for (const HistoryRecord& r : rows) by_lens[r.key.lens_id] = r;
  EXPECT_EQ(by_lens["L0"].station, "A");
  EXPECT_EQ(by_lens["L1"].station, "B2");
  EXPECT_EQ(by_lens["L0"].operator_name, "Ann, \"QC\"");
  EXPECT_EQ(by_lens["L1"].job, "J-7");
  EXPECT_EQ(by_lens["L1"].generator, "G-1");
  EXPECT_EQ(by_lens["L0"].lensqc_version, LENSQC_VERSION);
  const std::string csv = ReadText(out / "summary.csv");
  // The fixed columns as scripts read them (issue 28: derived from the figures table, the same
  // names and order as before), then the lens-level figures.
  EXPECT_EQ(csv.rfind("lens_id,status,verdict,rms_um,pv_um,mean_sphere_p95_dpt,cylinder_p95_dpt,"
                      "outliers,points_used,points_read,check_seconds,reason,design,measured,"
                      "design_sha256,measured_sha256,folder,station,operator,job,generator,"
                      "lensqc_version",
                      0),
            0u)
      << csv;
  // summary.json: a count a whole number, an undetermined figure null, the keys of the table.
  {
    const nlohmann::json lens = nlohmann::json::parse(ReadText(out / "summary.json"))["lenses"][0];
    for (const FigureSpec* f : FiguresOffered(kInSummary)) {
      ASSERT_TRUE(lens.contains(std::string(f->name))) << f->name;
      if (f->kind == FigureKind::kCount) {
        EXPECT_TRUE(lens[std::string(f->name)].is_number_integer()) << f->name;
      }
    }
  }
  EXPECT_NE(csv.find(Str(",A,\"Ann, \"\"QC\"\"\",J-7,G-1,", LENSQC_VERSION)), std::string::npos) << csv;
  EXPECT_NE(csv.find(",B2,"), std::string::npos) << csv;
  const nlohmann::json summary = nlohmann::json::parse(ReadText(out / "summary.json"));
  EXPECT_EQ(summary["lenses"][0]["station"], "A");
  EXPECT_EQ(summary["lenses"][1]["station"], "B2");
  EXPECT_EQ(summary["lenses"][0]["operator"], "Ann, \"QC\"");
  EXPECT_EQ(summary["lenses"][0]["generator"], "G-1");
  const nlohmann::json result =
      nlohmann::json::parse(ReadText(out / "lenses" / "L1" / "result.json"));
  EXPECT_EQ(result["options"]["station"], "B2");
  EXPECT_EQ(result["options"]["job"], "J-7");
  EXPECT_EQ(result["lensqc_version"], LENSQC_VERSION);
  BatchOptions elsewhere = o;
  elsewhere.defaults.station = "C";
  lenses[1].options.erase("station");
  EXPECT_EQ(RunBatch(lenses, elsewhere).skipped, 2u);
}

TEST(Manifest, WhoAndWhereColumnsAreCheckedFreeText) {
  const fs::path dir = testing::ScratchDir();
  WriteText(dir / "manifest.csv",
            "lens_id,design,measured,station,operator,job,generator\n"
            "L1,d.step,m.xyz,Line 3,Jörg,J-1,HSC-3\nL2,d.step,m.xyz,,,,\n");
  const std::vector<ManifestEntry> e = ReadManifest(dir / "manifest.csv");
  ASSERT_EQ(e.size(), 2u);
  EXPECT_EQ(e[0].options.at("station"), "Line 3");
  EXPECT_EQ(e[0].options.at("operator"), "Jörg");
  EXPECT_EQ(OptionsForEntry(e[0], {}).operator_name, "Jörg");
  EXPECT_FALSE(e[1].options.count("station"));
  ExpectManifestError("lens_id,design,measured,station\nL1,d.step,m.xyz,A\x01B\n",
                      {"manifest.csv:2", "column station", "control character"});
  ExpectManifestError(Str("lens_id,design,measured,operator\nL1,d.step,m.xyz,", std::string(65, 'x'), "\n"),
                      {"manifest.csv:2", "column operator", "65 characters", "at most 64"});
  ExpectManifestError("lens_id,design,measured,job\nL1,d.step,m.xyz,\xff\xfe\n",
                      {"manifest.csv:2", "column job", "not valid UTF-8"});
}

// Issue 31: a lens whose point file would need more memory than max_memory_mb (a manifest cell
// here) is an error of its own, said in its reason, and the batch goes on with the next.
TEST(Batch, ALensOverTheMemoryLimitIsAnErrorAndTheBatchGoesOn) {
  const fs::path out = testing::ScratchDir();
  std::vector<ManifestEntry> lenses = TwoGoodLenses();
  lenses[0].options["max_memory_mb"] = "1";
  const BatchResult b = RunBatch(lenses, Options(out, 2));
  EXPECT_EQ(b.checked, 2u);
  EXPECT_EQ(b.errors, 1u);
  EXPECT_EQ(b.pass, 1u);
  const auto rows = ByLens(b);
  EXPECT_EQ(rows.at("L0").verdict, Verdict::kError);
  EXPECT_NE(rows.at("L0").reason.find("needs about"), std::string::npos) << rows.at("L0").reason;
  EXPECT_NE(rows.at("L0").reason.find("more than --max-memory-mb 1"), std::string::npos);
  EXPECT_EQ(rows.at("L1").verdict, Verdict::kPass) << rows.at("L1").reason;
}

TEST(Batch, TwoOutputFoldersOnOneHistoryKeepEveryRow) {
  const fs::path dir = testing::ScratchDir();
  const std::vector<ManifestEntry> lenses = TwoGoodLenses();
  BatchOptions a = Options(dir / "a", 2), b = Options(dir / "b", 2);
  a.db_path = b.db_path = dir / "history.sqlite";
  EXPECT_EQ(RunBatch(lenses, a).checked, 2u);
  EXPECT_EQ(RunBatch(lenses, b).checked, 2u);  // other folders: checked into them
  EXPECT_EQ(History(dir / "history.sqlite").Count(), 4u);
  EXPECT_EQ(RunBatch(lenses, a).skipped, 2u);
  EXPECT_EQ(RunBatch(lenses, b).skipped, 2u);
  a.force = true;
  EXPECT_EQ(RunBatch(lenses, a).checked, 2u);
  EXPECT_EQ(History(dir / "history.sqlite").Count(), 6u);
}

TEST(Batch, AnErrorAfterAPassLeavesNoStaleReportThumbnailOrLink) {
  const fs::path dir = testing::ScratchDir();
  const BatchCase& c = SmallBatch();
  fs::copy_file(c.lenses[0].measured, dir / "m.xyz");
  ManifestEntry e = c.lenses[0];
  e.measured = dir / "m.xyz";
  const fs::path out = dir / "out";
  const BatchResult pass = RunBatch({e}, Options(out, 1));
  ASSERT_EQ(pass.pass, 1u);
  const fs::path lens = out / "lenses" / e.lens_id;
  for (const char* f : {"report.png", "report.pdf", "deviations.csv", "thumb.png", "result.json"})
    ASSERT_TRUE(fs::exists(lens / f)) << f;

  WriteText(dir / "m.xyz", "1 2 3\nbroken\n");  // the same lens measured again, badly
  const BatchResult error = RunBatch({e}, Options(out, 1));
  EXPECT_EQ(error.errors, 1u);
  EXPECT_EQ(error.ExitCode(), 2);
  for (const char* f : {"report.png", "report.pdf", "deviations.csv", "thumb.png"})
    EXPECT_FALSE(fs::exists(lens / f)) << f << " of the earlier pass left beside the error";
  EXPECT_NE(ReadText(lens / "result.json").find("\"verdict\": \"error\""), std::string::npos);
  const std::string html = ReadText(out / "index.html");
  EXPECT_EQ(html.find("report.png"), std::string::npos);
  EXPECT_EQ(html.find("thumb.png"), std::string::npos);
  EXPECT_NE(html.find("result.json"), std::string::npos);
  for (const auto& entry : fs::directory_iterator(lens))
    EXPECT_EQ(entry.path().filename(), "result.json") << "left: " << entry.path();
  // Checked again with a good file: every output is back.
  fs::copy_file(c.lenses[0].measured, dir / "m.xyz", fs::copy_options::overwrite_existing);
  EXPECT_EQ(RunBatch({e}, Options(out, 1)).pass, 1u);
  EXPECT_TRUE(fs::exists(lens / "thumb.png"));
}

TEST(Batch, NotRunLensesLinkNoEarlierOutputs) {
  const fs::path out = testing::ScratchDir();
  const std::vector<ManifestEntry> lenses = TwoGoodLenses();
  ASSERT_EQ(RunBatch(lenses, Options(out, 1)).pass, 2u);
  std::atomic<bool> stop{true};  // stopped before any lens
  BatchOptions o = Options(out, 1);
  o.force = true;
  o.stop = &stop;
  const BatchResult b = RunBatch(lenses, o);
  EXPECT_EQ(b.not_run, 2u);
  const std::string html = ReadText(out / "index.html");
  EXPECT_EQ(html.find("report.png"), std::string::npos);
  EXPECT_EQ(html.find("thumb.png"), std::string::npos);
}

// Expects RunBatch to refuse with InvalidInputError containing every part, writing nothing.
void ExpectRefused(const std::vector<ManifestEntry>& lenses, const BatchOptions& o,
                   const std::vector<std::string>& parts) {
  const bool existed = fs::exists(o.out_dir / "history.sqlite");
  try {
    RunBatch(lenses, o);
    ADD_FAILURE() << "not refused";
  } catch (const InvalidInputError& e) {
    for (const std::string& p : parts)
      EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what() << " lacks " << p;
  }
  EXPECT_EQ(fs::exists(o.out_dir / "history.sqlite"), existed);
}

TEST(Batch, RefusesOutputsOverInputs) {
  const fs::path dir = testing::ScratchDir();
  const BatchCase& c = SmallBatch();
  ManifestEntry e = c.lenses[0];
  // A measurement inside the lens tree the batch writes.
  fs::create_directories(dir / "out" / "lenses" / "L0");
  fs::copy_file(e.measured, dir / "out" / "lenses" / "L0" / "deviations.csv");
  e.measured = dir / "out" / "lenses" / "L0" / "deviations.csv";
  ExpectRefused({e}, Options(dir / "out", 1),
                {"the input measurement of lens 'L0'", "deviations.csv lies inside",
                 "choose another output folder"});
  EXPECT_EQ(ReadText(e.measured), ReadText(c.lenses[0].measured));
  // The history database, a summary and the manifest are outputs too.
  BatchOptions db = Options(dir / "o2", 1);
  db.db_path = c.lenses[0].measured;
  ExpectRefused({c.lenses[0]}, db, {"would replace the input measurement of lens 'L0'"});
  fs::create_directories(dir / "o3");
  WriteText(dir / "o3" / "summary.csv", "lens_id,design,measured\n");
  BatchOptions manifest = Options(dir / "o3", 1);
  manifest.other_inputs = {{dir / "o3" / "summary.csv", "--manifest"}};
  ExpectRefused({c.lenses[0]}, manifest, {"summary.csv would replace the input --manifest"});
  EXPECT_FALSE(fs::exists(dir / "o2"));
  // An output folder equal to or inside the lens folder layout.
  for (const fs::path& out : {dir / "layout", dir / "layout" / "qc"}) {
    BatchOptions o = Options(out, 1);
    o.lens_folder = dir / "layout";
    fs::create_directories(dir / "layout");
    ExpectRefused({c.lenses[0]}, o, {"is the lens folder", "or inside it"});
  }
  EXPECT_FALSE(fs::exists(dir / "layout" / "qc"));
  BatchOptions beside = Options(dir / "layout-qc", 1);  // a name prefix is not inside
  beside.lens_folder = dir / "layout";
  EXPECT_NO_THROW(RunBatch({c.lenses[7]}, beside));
}

// The largest |deviation| of a lens's deviations.csv, outliers left out (what its thumbnail's
// own symmetric scale covers when the PV tolerance is small).
double MaxAbsDeviationUm(const fs::path& csv) {
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  std::vector<std::string> header;
  for (std::stringstream h(line); std::getline(h, line, ',');) header.push_back(line);
  const auto col = [&](const char* name) {
    return std::find(header.begin(), header.end(), name) - header.begin();
  };
  const auto cd = col("deviation_um"), co = col("outlier");
  double worst = 0;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    for (std::stringstream r(line); std::getline(r, line, ',');) f.push_back(line);
    if (static_cast<long>(f.size()) <= std::max(cd, co) || f[cd].empty() || f[co] != "0") continue;
    worst = std::max(worst, std::abs(std::stod(f[cd])));
  }
  return worst;
}

TEST(Batch, ThumbnailsShareOneDrawnScaleUnlessPerLensAndTheIndexSpeaksToPeople) {
  const fs::path out = testing::ScratchDir();
  const std::vector<ManifestEntry> lenses = TwoGoodLenses();
  // A 0.5 um PV tolerance: the scales are the maps' own extremes (not +-PV/2), and both fail.
  BatchOptions o = Options(out, 2);
  o.defaults.tolerances.pv_um = 0.5;
  const BatchResult b = RunBatch(lenses, o);
  ASSERT_EQ(b.lenses.size(), 2u);
  const double m0 = MaxAbsDeviationUm(b.lenses[0].output_dir / "deviations.csv");
  const double m1 = MaxAbsDeviationUm(b.lenses[1].output_dir / "deviations.csv");
  ASSERT_GT(std::abs(m0 - m1), 0.01) << "the two lenses' noise differs";
  for (const BatchLensResult& l : b.lenses) {
    ASSERT_TRUE(l.has_thumbnail) << l.lens_id;
    EXPECT_NEAR(l.thumbnail_min_um, -std::max(m0, m1), 1e-9) << l.lens_id;
    EXPECT_NEAR(l.thumbnail_max_um, std::max(m0, m1), 1e-9) << l.lens_id;
  }
  const std::string html = ReadText(out / "index.html");
  EXPECT_NE(html.find("<div class=\"scale\"><div class=\"bar\""), std::string::npos);
  EXPECT_NE(html.find(Str("one colour scale for the batch, ", ThreeDigits(-std::max(m0, m1)),
                          " to ", ThreeDigits(std::max(m0, m1)), " \u00b5m")),
            std::string::npos);
  // The reason in words from result.json's criteria; summary.csv keeps the machine's text.
  for (const BatchLensResult& l : b.lenses) {
    ASSERT_EQ(l.record.verdict, Verdict::kFail) << l.record.reason;
    EXPECT_NE(html.find(Str("<td class=\"checked\">", l.record.started_utc.substr(0, 10), "<br>",
                            l.record.started_utc.substr(11, 8), "</td>")),
              std::string::npos)
        << l.record.started_utc;
    EXPECT_NE(html.find(Str("<div>PV ", ThreeDigits(l.record.figures.Get("pv_um")), " \u00b5m over 0.5 \u00b5m, "
                            "beyond the guard band")),
              std::string::npos)
        << l.lens_id;
  }
  EXPECT_EQ(html.find("pv_um "), std::string::npos);
  const std::string csv = ReadText(out / "summary.csv");
  EXPECT_NE(csv.find(b.lenses[0].record.reason), std::string::npos);
  EXPECT_NE(b.lenses[0].record.reason.find("pv_um "), std::string::npos)
      << b.lenses[0].record.reason;

  // Per-lens scales: the same (skipped) checks, each thumbnail on its own range, shown under it.
  o.per_lens_scale = true;
  const BatchResult p = RunBatch(lenses, o);
  EXPECT_EQ(p.skipped, 2u);
  EXPECT_NEAR(p.lenses[0].thumbnail_max_um, m0, 1e-9);
  EXPECT_NEAR(p.lenses[1].thumbnail_max_um, m1, 1e-9);
  EXPECT_NEAR(p.lenses[0].thumbnail_min_um, -m0, 1e-9);
  const std::string per_lens = ReadText(out / "index.html");
  EXPECT_EQ(per_lens.find("<div class=\"scale\">"), std::string::npos);
  EXPECT_EQ(Occurrences(per_lens, "<div class=\"bar small\""), 2u);
  // The skipped lenses' reasons still come from their result.json.
  EXPECT_NE(per_lens.find("beyond the guard band"), std::string::npos);
}

// Issue 30: a batch's pairs in its records. Two lenses of job 4711 (R, L) whose checks' result.json
// give the made prism (R 0.5 base up, L 0.1 base up): a vertical imbalance of 0.4 against 0.33,
// fail, in summary.json's "pairs", in pairs.csv and in pair.json; a lens without a job in none.
TEST(Batch, PairsAreInSummaryJsonAndPairsCsv) {
  const fs::path out = testing::ScratchDir();
  BatchResult b;
  for (const auto& [id, eye, up_dpt] : std::vector<std::tuple<std::string, std::string, double>>{
           {"A1", "R", 0.5}, {"B1", "", 0.0}, {"A2", "L", 0.1}}) {
    BatchLensResult l;
    l.lens_id = id;
    l.status = LensStatus::kChecked;
    l.record.verdict = Verdict::kPass;
    l.record.key.lens_id = id;
    l.output_dir = out / "lenses" / id;
    l.outputs_current = true;
    fs::create_directories(l.output_dir);
    WriteText(l.output_dir / "result.json",
              nlohmann::json{{"lens_id", id},
                             {"verdict", "pass"},
                             {"lens_power", {{"prism_dpt", up_dpt}, {"prism_base_deg", 90}}},
                             {"job", eye.empty() ? nlohmann::json()
                                                 : nlohmann::json{{"job", "4711"}, {"eye", eye}}}}
                  .dump());
    b.lenses.push_back(std::move(l));
  }
  BatchOptions o;
  o.out_dir = out;
  WriteBatchOutputs(b, o);
  ASSERT_EQ(b.pairs.size(), 1u);
  EXPECT_EQ(b.pairs_csv, out / "pairs.csv");

  std::ifstream in(out / "summary.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  ASSERT_TRUE(j["pairs"].is_array());
  ASSERT_EQ(j["pairs"].size(), 1u);
  const nlohmann::json& p = j["pairs"][0];
  EXPECT_EQ(p["job"], "4711");
  EXPECT_EQ(p["right"]["lens_id"], "A1");
  EXPECT_EQ(p["left"]["lens_id"], "A2");
  EXPECT_EQ(p["verdict"], "fail");
  EXPECT_NEAR(p["vertical_imbalance_dpt"].get<double>(), 0.4, 1e-12);
  EXPECT_NEAR(p["horizontal_imbalance_dpt"].get<double>(), 0, 1e-12);
  EXPECT_DOUBLE_EQ(p["vertical_limit_dpt"].get<double>(), 0.33);
  EXPECT_DOUBLE_EQ(p["horizontal_limit_dpt"].get<double>(), 0.67);
  EXPECT_EQ(p["folder"], "pairs/A1+A2");
  EXPECT_TRUE(fs::is_regular_file(out / "pairs" / "A1+A2" / "pair.json"));

  const std::string csv = ReadText(out / "pairs.csv");
  std::istringstream lines(csv);
  std::string header, row, extra;
  std::getline(lines, header);
  std::getline(lines, row);
  EXPECT_FALSE(std::getline(lines, extra)) << csv;
  EXPECT_EQ(header.rfind("job,right_lens_id,left_lens_id,verdict,vertical_imbalance_dpt,"
                         "vertical_limit_dpt,horizontal_imbalance_dpt,horizontal_limit_dpt,",
                         0),
            0u)
      << header;
  EXPECT_EQ(row.rfind("4711,A1,A2,fail,0.4,0.33,", 0), 0u) << row;
  EXPECT_NE(row.find(",0.67,"), std::string::npos) << row;
  EXPECT_NE(row.find(",pairs/A1+A2"), std::string::npos) << row;
  EXPECT_NE(ReadText(out / "index.html").find("pair 4711 (A1 R, A2 L): fail"), std::string::npos);

  // Without pairs: an empty array and a pairs.csv of its header alone.
  b.lenses.erase(b.lenses.begin() + 2);
  WriteBatchOutputs(b, o);
  std::ifstream again(out / "summary.json");
  EXPECT_TRUE(nlohmann::json::parse(again)["pairs"].empty());
  EXPECT_EQ(ReadText(out / "pairs.csv"), header + "\n");
}

TEST(Batch, JobsAreCappedAtTheCores) {
  const BatchCase& c = SmallBatch();
  std::vector<ManifestEntry> lenses = {c.lenses[6], c.lenses[7]};  // fast: broken files
  BatchOptions o = Options(testing::ScratchDir(), 100000);
  const BatchResult b = RunBatch(lenses, o);
  EXPECT_EQ(b.jobs_capped_from, 100000);
  EXPECT_LE(b.jobs, static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
  EXPECT_LE(b.jobs, 2);
  EXPECT_EQ(RunBatch(lenses, Options(testing::ScratchDir() / "one", 1)).jobs_capped_from, 0);
}

}  // namespace
}  // namespace lensqc::qc
