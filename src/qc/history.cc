#include "qc/history.h"

#include <sqlite3.h>

#include <cmath>
#include <mutex>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::qc {
namespace {

// 1: rows unique on the key (a re-check replaced its row). 2: append-only, with the version.
// 3: the lens-level figures (form language, reference points, placement) as a JSON object.
constexpr int kSchemaVersion = 3;

constexpr const char* kColumnDefinitions = R"sql(
  id INTEGER PRIMARY KEY,
  lens_id TEXT NOT NULL,
  started_utc TEXT NOT NULL,
  finished_utc TEXT NOT NULL,
  design_path TEXT NOT NULL,
  design_sha256 TEXT NOT NULL,
  measured_path TEXT NOT NULL,
  measured_sha256 TEXT NOT NULL,
  options_json TEXT NOT NULL,
  options_sha256 TEXT NOT NULL,
  verdict TEXT NOT NULL,
  reason TEXT NOT NULL,
  rms_um REAL, pv_um REAL, min_um REAL, max_um REAL,
  mean_sphere_p95_dpt REAL, cylinder_p95_dpt REAL,
  points_read INTEGER NOT NULL, points_used INTEGER NOT NULL, outliers INTEGER NOT NULL,
  check_seconds REAL NOT NULL,
  output_dir TEXT NOT NULL,
  lensqc_version TEXT NOT NULL DEFAULT '',
  figures_json TEXT NOT NULL DEFAULT '{}'
)sql";

// The key lookup and the folder lookup of a batch's skip test stay fast with many rows.
constexpr const char* kIndexes =
    "CREATE INDEX IF NOT EXISTS checks_key ON checks (lens_id, design_sha256, measured_sha256, "
    "options_sha256);\n"
    "CREATE INDEX IF NOT EXISTS checks_folder ON checks (output_dir);\n";

// The version 1 columns, all kept by the migration (lensqc_version stays empty).
constexpr const char* kVersion1Columns =
    "id, lens_id, started_utc, finished_utc, design_path, design_sha256, measured_path, "
    "measured_sha256, options_json, options_sha256, verdict, reason, rms_um, pv_um, min_um, "
    "max_um, mean_sphere_p95_dpt, cylinder_p95_dpt, points_read, points_used, outliers, "
    "check_seconds, output_dir";

constexpr const char* kColumns =
    "lens_id, design_sha256, measured_sha256, options_sha256, started_utc, finished_utc, "
    "design_path, measured_path, options_json, verdict, reason, rms_um, pv_um, min_um, max_um, "
    "mean_sphere_p95_dpt, cylinder_p95_dpt, points_read, points_used, outliers, check_seconds, "
    "output_dir, lensqc_version, figures_json, id";

Verdict ParseVerdict(const std::string& s) {
  for (Verdict v : {Verdict::kPass, Verdict::kFail, Verdict::kIndeterminate, Verdict::kError})
    if (s == ToString(v)) return v;
  return Verdict::kError;
}

struct Statement {
  sqlite3_stmt* stmt = nullptr;
  ~Statement() { sqlite3_finalize(stmt); }
};

}  // namespace

struct History::Impl {
  std::filesystem::path path;
  sqlite3* db = nullptr;
  mutable std::mutex mutex;

  ~Impl() { sqlite3_close(db); }

  [[noreturn]] void Fail(const std::string& what) const {
    throw IoError(Str(path.string(), ": ", what, ": ", db ? sqlite3_errmsg(db) : "no database"));
  }
  void Exec(const char* sql) const {
    char* message = nullptr;
    if (sqlite3_exec(db, sql, nullptr, nullptr, &message) != SQLITE_OK) {
      const std::string m = message ? message : "unknown error";
      sqlite3_free(message);
      throw IoError(Str(path.string(), ": ", m));
    }
  }
  void Prepare(Statement& s, const std::string& sql) const {
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &s.stmt, nullptr) != SQLITE_OK)
      Fail("cannot prepare a statement");
  }
  static void BindText(Statement& s, int i, const std::string& v) {
    sqlite3_bind_text(s.stmt, i, v.c_str(), static_cast<int>(v.size()), SQLITE_TRANSIENT);
  }
  static void BindReal(Statement& s, int i, double v) {
    if (std::isfinite(v)) sqlite3_bind_double(s.stmt, i, v);
    else sqlite3_bind_null(s.stmt, i);
  }
  static std::string Text(Statement& s, int i) {
    const unsigned char* t = sqlite3_column_text(s.stmt, i);
    return t ? reinterpret_cast<const char*>(t) : "";
  }
  static double Real(Statement& s, int i) {
    return sqlite3_column_type(s.stmt, i) == SQLITE_NULL ? kUnset : sqlite3_column_double(s.stmt, i);
  }
  static HistoryRecord Row(Statement& s) {
    HistoryRecord r;
    r.key = {Text(s, 0), Text(s, 1), Text(s, 2), Text(s, 3)};
    r.started_utc = Text(s, 4);
    r.finished_utc = Text(s, 5);
    r.design_path = Text(s, 6);
    r.measured_path = Text(s, 7);
    r.options_json = Text(s, 8);
    r.verdict = ParseVerdict(Text(s, 9));
    r.reason = Text(s, 10);
    r.rms_um = Real(s, 11);
    r.pv_um = Real(s, 12);
    r.min_um = Real(s, 13);
    r.max_um = Real(s, 14);
    r.mean_sphere_p95_dpt = Real(s, 15);
    r.cylinder_p95_dpt = Real(s, 16);
    r.points_read = sqlite3_column_int64(s.stmt, 17);
    r.points_used = sqlite3_column_int64(s.stmt, 18);
    r.outliers = sqlite3_column_int64(s.stmt, 19);
    r.check_seconds = sqlite3_column_double(s.stmt, 20);
    r.output_dir = Text(s, 21);
    r.lensqc_version = Text(s, 22);
    r.figures_json = Text(s, 23);
    r.row_id = sqlite3_column_int64(s.stmt, 24);
    return r;
  }
};

HistoryRecord MakeHistoryRecord(const CheckResult& result, const HistoryKey& key,
                                const std::string& options_json, const std::string& started_utc,
                                const std::string& finished_utc,
                                const std::filesystem::path& output_dir) {
  HistoryRecord r;
  r.key = key;
  r.started_utc = started_utc;
  r.finished_utc = finished_utc;
  r.design_path = result.options.design_path.string();
  r.measured_path = result.options.measured_path.string();
  r.options_json = options_json;
  r.verdict = result.verdict;
  r.reason = result.reason;
  if (result.verdict != Verdict::kError) {
    r.rms_um = result.deviation.rms_um;
    r.pv_um = result.deviation.pv_um;
    r.min_um = result.deviation.min_um;
    r.max_um = result.deviation.max_um;
    r.mean_sphere_p95_dpt = result.power.mean_sphere_p95_abs_dpt;
    r.cylinder_p95_dpt = result.power.cylinder_p95_abs_dpt;
  }
  r.points_read = static_cast<long>(result.points_read);
  r.points_used = static_cast<long>(result.points_used);
  r.outliers = static_cast<long>(result.outliers);
  r.check_seconds = result.seconds;
  r.output_dir = output_dir.string();
  nlohmann::json figures = nlohmann::json::object();
  for (const auto& [name, value] : CheckFigureColumns(result))
    figures[name] = std::isfinite(value) ? nlohmann::json(value) : nlohmann::json();
  r.figures_json = figures.dump();
  return r;
}

History::History(const std::filesystem::path& path) : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  std::error_code ec;
  if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path(), ec);
  if (sqlite3_open_v2(path.c_str(), &impl_->db,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                      nullptr) != SQLITE_OK)
    impl_->Fail("cannot open the history database");
  // Another process (a second batch on the same database) may hold the write lock briefly.
  sqlite3_busy_timeout(impl_->db, 10000);
  int v = 0;
  {
    Statement version;  // finalized before the pragmas below (an open statement is a transaction)
    impl_->Prepare(version, "PRAGMA user_version");
    if (sqlite3_step(version.stmt) != SQLITE_ROW) impl_->Fail("not an SQLite database");
    v = sqlite3_column_int(version.stmt, 0);
  }
  if (v > kSchemaVersion)
    throw IoError(Str(path.string(), ": history schema version ", v,
                      " is newer than this lensqc understands (", kSchemaVersion, ")"));
  // WAL: a reader (a browser of the history, a second batch) never blocks the writer, and a
  // killed process leaves every committed row intact. synchronous=FULL also survives power loss.
  impl_->Exec("PRAGMA journal_mode=WAL");
  impl_->Exec("PRAGMA synchronous=FULL");
  if (v < kSchemaVersion) {
    // One transaction: a second process opening the database at the same time waits, then sees
    // version 2; a failure leaves version 1 untouched.
    impl_->Exec("BEGIN IMMEDIATE");
    try {
      bool has_table = false;
      {
        Statement t;
        impl_->Prepare(t, "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'checks'");
        has_table = sqlite3_step(t.stmt) == SQLITE_ROW;
      }
      int now = 0;  // read again inside the transaction: another process may have migrated
      {
        Statement version;
        impl_->Prepare(version, "PRAGMA user_version");
        if (sqlite3_step(version.stmt) == SQLITE_ROW) now = sqlite3_column_int(version.stmt, 0);
      }
      if (now == 2 && has_table) {
        // Version 2 lacks only the figures column: added in place, every row kept.
        impl_->Exec("ALTER TABLE checks ADD COLUMN figures_json TEXT NOT NULL DEFAULT '{}';");
        impl_->Exec(Str("PRAGMA user_version=", kSchemaVersion).c_str());
      } else if (now < kSchemaVersion) {
        if (has_table) {
          // Version 1 (or an unversioned table of the same columns): SQLite cannot drop a UNIQUE
          // constraint, so the rows move to a new table with their ids.
          impl_->Exec(Str("CREATE TABLE checks_v2 (", kColumnDefinitions, ");").c_str());
          impl_->Exec(Str("INSERT INTO checks_v2 (", kVersion1Columns, ") SELECT ",
                          kVersion1Columns, " FROM checks ORDER BY id;").c_str());
          impl_->Exec("DROP TABLE checks; ALTER TABLE checks_v2 RENAME TO checks;");
        } else {
          impl_->Exec(Str("CREATE TABLE checks (", kColumnDefinitions, ");").c_str());
        }
        impl_->Exec(kIndexes);
        impl_->Exec(Str("PRAGMA user_version=", kSchemaVersion).c_str());
      }
      impl_->Exec("COMMIT");
    } catch (...) {
      sqlite3_exec(impl_->db, "ROLLBACK", nullptr, nullptr, nullptr);
      throw;
    }
  }
}

History::~History() = default;
History::History(History&&) noexcept = default;
History& History::operator=(History&&) noexcept = default;

const std::filesystem::path& History::Path() const { return impl_->path; }

long long History::Record(const HistoryRecord& r) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  Statement s;
  // A plain insert: the history is append-only, a re-check of the same key is a row of its own.
  impl_->Prepare(
      s, Str("INSERT INTO checks (lens_id, design_sha256, measured_sha256, options_sha256, "
             "started_utc, finished_utc, design_path, measured_path, options_json, verdict, "
             "reason, rms_um, pv_um, min_um, max_um, mean_sphere_p95_dpt, cylinder_p95_dpt, "
             "points_read, points_used, outliers, check_seconds, output_dir, lensqc_version, "
             "figures_json) "
             "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, "
             "?17, ?18, ?19, ?20, ?21, ?22, ?23, ?24)"));
  Impl::BindText(s, 1, r.key.lens_id);
  Impl::BindText(s, 2, r.key.design_sha256);
  Impl::BindText(s, 3, r.key.measured_sha256);
  Impl::BindText(s, 4, r.key.options_sha256);
  Impl::BindText(s, 5, r.started_utc);
  Impl::BindText(s, 6, r.finished_utc);
  Impl::BindText(s, 7, r.design_path);
  Impl::BindText(s, 8, r.measured_path);
  Impl::BindText(s, 9, r.options_json);
  Impl::BindText(s, 10, ToString(r.verdict));
  Impl::BindText(s, 11, r.reason);
  Impl::BindReal(s, 12, r.rms_um);
  Impl::BindReal(s, 13, r.pv_um);
  Impl::BindReal(s, 14, r.min_um);
  Impl::BindReal(s, 15, r.max_um);
  Impl::BindReal(s, 16, r.mean_sphere_p95_dpt);
  Impl::BindReal(s, 17, r.cylinder_p95_dpt);
  sqlite3_bind_int64(s.stmt, 18, r.points_read);
  sqlite3_bind_int64(s.stmt, 19, r.points_used);
  sqlite3_bind_int64(s.stmt, 20, r.outliers);
  sqlite3_bind_double(s.stmt, 21, r.check_seconds);
  Impl::BindText(s, 22, r.output_dir);
  Impl::BindText(s, 23, r.lensqc_version);
  Impl::BindText(s, 24, r.figures_json.empty() ? std::string("{}") : r.figures_json);
  // One statement in its own transaction: the row is there whole or not at all.
  impl_->Exec("BEGIN IMMEDIATE");
  if (sqlite3_step(s.stmt) != SQLITE_DONE) {
    const std::string message = sqlite3_errmsg(impl_->db);
    sqlite3_exec(impl_->db, "ROLLBACK", nullptr, nullptr, nullptr);
    throw IoError(Str(impl_->path.string(), ": cannot record lens '", r.key.lens_id, "': ", message));
  }
  const long long id = sqlite3_last_insert_rowid(impl_->db);
  impl_->Exec("COMMIT");
  return id;
}

std::optional<HistoryRecord> History::Find(const HistoryKey& key) const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  Statement s;
  impl_->Prepare(s, Str("SELECT ", kColumns,
                        " FROM checks WHERE lens_id = ?1 AND design_sha256 = ?2 AND "
                        "measured_sha256 = ?3 AND options_sha256 = ?4 ORDER BY id DESC LIMIT 1"));
  Impl::BindText(s, 1, key.lens_id);
  Impl::BindText(s, 2, key.design_sha256);
  Impl::BindText(s, 3, key.measured_sha256);
  Impl::BindText(s, 4, key.options_sha256);
  const int rc = sqlite3_step(s.stmt);
  if (rc == SQLITE_ROW) return Impl::Row(s);
  if (rc != SQLITE_DONE) impl_->Fail("cannot query the history");
  return std::nullopt;
}

std::optional<HistoryRecord> History::LatestInFolder(const std::string& output_dir) const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  Statement s;
  impl_->Prepare(s, Str("SELECT ", kColumns,
                        " FROM checks WHERE output_dir = ?1 ORDER BY id DESC LIMIT 1"));
  Impl::BindText(s, 1, output_dir);
  const int rc = sqlite3_step(s.stmt);
  if (rc == SQLITE_ROW) return Impl::Row(s);
  if (rc != SQLITE_DONE) impl_->Fail("cannot query the history");
  return std::nullopt;
}

size_t History::Count() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  Statement s;
  impl_->Prepare(s, "SELECT COUNT(*) FROM checks");
  if (sqlite3_step(s.stmt) != SQLITE_ROW) impl_->Fail("cannot count the history");
  return static_cast<size_t>(sqlite3_column_int64(s.stmt, 0));
}

std::vector<HistoryRecord> History::All() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  Statement s;
  impl_->Prepare(s, Str("SELECT ", kColumns, " FROM checks ORDER BY id"));
  std::vector<HistoryRecord> rows;
  int rc;
  while ((rc = sqlite3_step(s.stmt)) == SQLITE_ROW) rows.push_back(Impl::Row(s));
  if (rc != SQLITE_DONE) impl_->Fail("cannot read the history");
  return rows;
}

}  // namespace lensqc::qc
