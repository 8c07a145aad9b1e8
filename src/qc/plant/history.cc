#include "qc/plant/history.h"

#include <sqlite3.h>

#include <cmath>
#include <mutex>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "core/log.h"
#include "qc/plant/history_backend.h"

namespace lensqc::qc {
namespace history_internal {

const std::vector<std::string>& RecordColumnNames() {
  static const std::vector<std::string> names = {
      "lens_id", "design_sha256", "measured_sha256", "options_sha256", "started_utc",
      "finished_utc", "design_path", "measured_path", "options_json", "verdict", "reason",
      "rms_um", "pv_um", "min_um", "max_um", "mean_sphere_p95_dpt", "cylinder_p95_dpt",
      "points_read", "points_used", "outliers", "check_seconds", "output_dir", "lensqc_version",
      "figures_json", "station", "operator_name", "job", "generator"};
  return names;
}

std::vector<ColumnValue> RecordColumnValues(const HistoryRecord& r) {
  return {r.key.lens_id, r.key.design_sha256, r.key.measured_sha256, r.key.options_sha256,
          r.started_utc, r.finished_utc, r.design_path, r.measured_path, r.options_json,
          std::string(ToString(r.verdict)), r.reason, r.rms_um, r.pv_um, r.min_um, r.max_um,
          r.mean_sphere_p95_dpt, r.cylinder_p95_dpt, static_cast<long long>(r.points_read),
          static_cast<long long>(r.points_used), static_cast<long long>(r.outliers),
          r.check_seconds, r.output_dir, r.lensqc_version,
          r.figures_json.empty() ? std::string("{}") : r.figures_json, r.station,
          r.operator_name, r.job, r.generator};
}

std::string SelectedColumns() {
  std::string out;
  for (const std::string& n : RecordColumnNames()) out += n + ", ";
  return out + "id";
}

HistoryRecord RecordFromColumns(const std::function<std::string(int)>& text,
                                const std::function<double(int)>& real,
                                const std::function<long long(int)>& integer) {
  HistoryRecord r;
  r.key = {text(0), text(1), text(2), text(3)};
  r.started_utc = text(4);
  r.finished_utc = text(5);
  r.design_path = text(6);
  r.measured_path = text(7);
  r.options_json = text(8);
  r.verdict = VerdictFromString(text(9));
  r.reason = text(10);
  r.rms_um = real(11);
  r.pv_um = real(12);
  r.min_um = real(13);
  r.max_um = real(14);
  r.mean_sphere_p95_dpt = real(15);
  r.cylinder_p95_dpt = real(16);
  r.points_read = static_cast<long>(integer(17));
  r.points_used = static_cast<long>(integer(18));
  r.outliers = static_cast<long>(integer(19));
  r.check_seconds = real(20);
  if (!std::isfinite(r.check_seconds)) r.check_seconds = 0;
  r.output_dir = text(21);
  r.lensqc_version = text(22);
  r.figures_json = text(23);
  if (r.figures_json.empty()) r.figures_json = "{}";
  r.station = text(24);
  r.operator_name = text(25);
  r.job = text(26);
  r.generator = text(27);
  r.row_id = integer(28);
  return r;
}

}  // namespace history_internal

namespace {

using namespace history_internal;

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
  figures_json TEXT NOT NULL DEFAULT '{}',
  station TEXT NOT NULL DEFAULT '',
  operator_name TEXT NOT NULL DEFAULT '',
  job TEXT NOT NULL DEFAULT '',
  generator TEXT NOT NULL DEFAULT ''
)sql";

// The key lookup and the folder lookup of a batch's skip test stay fast with many rows.
constexpr const char* kIndexes =
    "CREATE INDEX IF NOT EXISTS checks_key ON checks (lens_id, design_sha256, measured_sha256, "
    "options_sha256);\n"
    "CREATE INDEX IF NOT EXISTS checks_folder ON checks (output_dir);\n";

// The version 1 columns, all kept by the migration (the later ones take their defaults).
constexpr const char* kVersion1Columns =
    "id, lens_id, started_utc, finished_utc, design_path, design_sha256, measured_path, "
    "measured_sha256, options_json, options_sha256, verdict, reason, rms_um, pv_um, min_um, "
    "max_um, mean_sphere_p95_dpt, cylinder_p95_dpt, points_read, points_used, outliers, "
    "check_seconds, output_dir";

// The columns each version after 2 added, in place (ALTER TABLE keeps every row).
constexpr const char* kAddedInVersion3 =
    "ALTER TABLE checks ADD COLUMN figures_json TEXT NOT NULL DEFAULT '{}';";
constexpr const char* kAddedInVersion4 =
    "ALTER TABLE checks ADD COLUMN station TEXT NOT NULL DEFAULT '';"
    "ALTER TABLE checks ADD COLUMN operator_name TEXT NOT NULL DEFAULT '';"
    "ALTER TABLE checks ADD COLUMN job TEXT NOT NULL DEFAULT '';"
    "ALTER TABLE checks ADD COLUMN generator TEXT NOT NULL DEFAULT '';";

struct Statement {
  sqlite3_stmt* stmt = nullptr;
  ~Statement() { sqlite3_finalize(stmt); }
};

// What an SQLite store is opened for.
enum class SqliteMode {
  kWriter,   // batch, watch: created if missing, migrated
  kReader,   // trend: read-only, the current schema only
  kMigrate,  // lensqc history migrate: a writer that refuses a file without a history table
};

// The SQLite store: one file, WAL, every write in its own immediate transaction.
class SqliteStore : public Store {
 public:
  SqliteStore(const std::filesystem::path& path, SqliteMode mode);
  ~SqliteStore() override { sqlite3_close(db_); }
  int OpenedVersion() const { return opened_version_; }
  long long Record(const HistoryRecord& record) override;
  std::optional<HistoryRecord> Find(const HistoryKey& key) override;
  std::optional<HistoryRecord> LatestInFolder(const std::string& output_dir) override;
  size_t Count() override;
  std::vector<HistoryRecord> All() override;

 private:
  [[noreturn]] void Fail(const std::string& what) const {
    throw IoError(Str(path_.string(), ": ", what, ": ", db_ ? sqlite3_errmsg(db_) : "no database"));
  }
  void Exec(const char* sql) const {
    char* message = nullptr;
    if (sqlite3_exec(db_, sql, nullptr, nullptr, &message) != SQLITE_OK) {
      const std::string m = message ? message : "unknown error";
      sqlite3_free(message);
      throw IoError(Str(path_.string(), ": ", m));
    }
  }
  void Prepare(Statement& s, const std::string& sql) const {
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &s.stmt, nullptr) != SQLITE_OK)
      Fail("cannot prepare a statement");
  }
  int UserVersion() const {
    Statement version;  // finalized at once (an open statement is a transaction)
    Prepare(version, "PRAGMA user_version");
    if (sqlite3_step(version.stmt) != SQLITE_ROW) Fail("not an SQLite database");
    return sqlite3_column_int(version.stmt, 0);
  }
  void Open(SqliteMode mode);
  bool HasTable() const {
    Statement t;
    Prepare(t, "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'checks'");
    return sqlite3_step(t.stmt) == SQLITE_ROW;
  }
  void Migrate();
  static HistoryRecord Row(Statement& s) {
    sqlite3_stmt* st = s.stmt;
    return RecordFromColumns(
        [st](int i) {
          const unsigned char* t = sqlite3_column_text(st, i);
          return t ? std::string(reinterpret_cast<const char*>(t)) : std::string();
        },
        [st](int i) {
          return sqlite3_column_type(st, i) == SQLITE_NULL ? kUnset : sqlite3_column_double(st, i);
        },
        [st](int i) { return static_cast<long long>(sqlite3_column_int64(st, i)); });
  }
  std::optional<HistoryRecord> One(Statement& s) const {
    const int rc = sqlite3_step(s.stmt);
    if (rc == SQLITE_ROW) return Row(s);
    if (rc != SQLITE_DONE) Fail("cannot query the history");
    return std::nullopt;
  }

  std::filesystem::path path_;
  sqlite3* db_ = nullptr;
  int opened_version_ = 0;  // the schema version the file had when opened
};

// `path` as the path of an SQLite file: URI ("file:..."), its '%', '?' and '#' escaped.
std::string FileUri(const std::filesystem::path& path) {
  std::string uri = "file:";
  for (char c : path.string()) {
    if (c == '%' || c == '?' || c == '#')
      uri += Str("%", c == '%' ? "25" : c == '?' ? "3f" : "23");
    else
      uri += c;
  }
  return uri;
}

SqliteStore::SqliteStore(const std::filesystem::path& path, SqliteMode mode) : path_(path) {
  try {
    Open(mode);
  } catch (...) {
    // Closed here (no destructor runs): a refused database keeps no -wal or -shm of ours.
    sqlite3_close(db_);
    db_ = nullptr;
    throw;
  }
}

void SqliteStore::Open(SqliteMode mode) {
  const std::filesystem::path& path = path_;
  if (mode == SqliteMode::kReader) {
    // No -wal and no -shm beside it: no writer has it open (a writer's last close removes both)
    // and the file holds every committed row, read as immutable, which makes neither file.
    // Otherwise through the writers' WAL, whose files are there already.
    std::error_code ec;
    const bool quiet = !std::filesystem::exists(path.string() + "-wal", ec) &&
                       !std::filesystem::exists(path.string() + "-shm", ec);
    const std::string uri = FileUri(path) + (quiet ? "?mode=ro&immutable=1" : "?mode=ro");
    if (sqlite3_open_v2(uri.c_str(), &db_,
                        SQLITE_OPEN_READONLY | SQLITE_OPEN_URI | SQLITE_OPEN_FULLMUTEX,
                        nullptr) != SQLITE_OK)
      Fail("cannot open the history database");
  } else {
    std::error_code ec;
    if (path.has_parent_path()) std::filesystem::create_directories(path.parent_path(), ec);
    if (sqlite3_open_v2(path.c_str(), &db_,
                        SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_FULLMUTEX,
                        nullptr) != SQLITE_OK)
      Fail("cannot open the history database");
  }
  // Another process (a second batch on the same database) may hold the write lock briefly.
  sqlite3_busy_timeout(db_, 10000);
  const int v = opened_version_ = UserVersion();
  if (v > kSchemaVersion)
    throw IoError(Str(path.string(), ": history schema version ", v,
                      " is newer than this lensqc understands (", kSchemaVersion, ")"));
  if (mode != SqliteMode::kWriter && !HasTable())
    throw IoError(Str(path.string(), ": not a lensqc history (no table 'checks')"));
  if (mode == SqliteMode::kReader) {
    if (v < kSchemaVersion)
      throw IoError(Str(path.string(), ": history schema version ", v, " is older than this "
                        "lensqc's (", kSchemaVersion, "); a reader does not change it: "
                        "'lensqc history migrate --db ", path.string(), "' migrates it"));
    return;
  }
  // WAL: a reader (a browser of the history, a second batch) never blocks the writer, and a
  // killed process leaves every committed row intact. synchronous=FULL also survives power loss.
  Exec("PRAGMA journal_mode=WAL");
  Exec("PRAGMA synchronous=FULL");
  if (v < kSchemaVersion) Migrate();
}

void SqliteStore::Migrate() {
  // One transaction: a second process opening the database at the same time waits, then sees
  // the new version; a failure leaves the old one untouched.
  Exec("BEGIN IMMEDIATE");
  try {
    const bool has_table = HasTable();
    const int now = UserVersion();  // read again inside the transaction: another may have migrated
    if (now < kSchemaVersion) {
      if (has_table && now >= 2) {
        // Versions 2 and 3 lack only columns: added in place, every row kept.
        if (now < 3) Exec(kAddedInVersion3);
        Exec(kAddedInVersion4);
      } else if (has_table) {
        // Version 1 (or an unversioned table of the same columns): SQLite cannot drop a UNIQUE
        // constraint, so the rows move to a new table with their ids.
        Exec(Str("CREATE TABLE checks_new (", kColumnDefinitions, ");").c_str());
        Exec(Str("INSERT INTO checks_new (", kVersion1Columns, ") SELECT ", kVersion1Columns,
                 " FROM checks ORDER BY id;").c_str());
        Exec("DROP TABLE checks; ALTER TABLE checks_new RENAME TO checks;");
      } else {
        Exec(Str("CREATE TABLE checks (", kColumnDefinitions, ");").c_str());
      }
      Exec(kIndexes);
      Exec(Str("PRAGMA user_version=", kSchemaVersion).c_str());
    }
    Exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

long long SqliteStore::Record(const HistoryRecord& r) {
  Statement s;
  const std::vector<std::string>& names = RecordColumnNames();
  std::string columns, params;
  for (size_t i = 0; i < names.size(); ++i) {
    columns += (i ? ", " : "") + names[i];
    params += Str(i ? ", ?" : "?", i + 1);
  }
  // A plain insert: the history is append-only, a re-check of the same key is a row of its own.
  Prepare(s, Str("INSERT INTO checks (", columns, ") VALUES (", params, ")"));
  const std::vector<ColumnValue> values = RecordColumnValues(r);
  for (size_t i = 0; i < values.size(); ++i) {
    const int at = static_cast<int>(i + 1);
    if (const auto* t = std::get_if<std::string>(&values[i]))
      sqlite3_bind_text(s.stmt, at, t->c_str(), static_cast<int>(t->size()), SQLITE_TRANSIENT);
    else if (const auto* d = std::get_if<double>(&values[i]))
      std::isfinite(*d) ? sqlite3_bind_double(s.stmt, at, *d) : sqlite3_bind_null(s.stmt, at);
    else
      sqlite3_bind_int64(s.stmt, at, std::get<long long>(values[i]));
  }
  // One statement in its own transaction: the row is there whole or not at all.
  Exec("BEGIN IMMEDIATE");
  if (sqlite3_step(s.stmt) != SQLITE_DONE) {
    const std::string message = sqlite3_errmsg(db_);
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw IoError(Str(path_.string(), ": cannot record lens '", r.key.lens_id, "': ", message));
  }
  const long long id = sqlite3_last_insert_rowid(db_);
  Exec("COMMIT");
  return id;
}

std::optional<HistoryRecord> SqliteStore::Find(const HistoryKey& key) {
  Statement s;
  Prepare(s, Str("SELECT ", SelectedColumns(),
                 " FROM checks WHERE lens_id = ?1 AND design_sha256 = ?2 AND "
                 "measured_sha256 = ?3 AND options_sha256 = ?4 ORDER BY id DESC LIMIT 1"));
  int i = 1;
  for (const std::string* v :
       {&key.lens_id, &key.design_sha256, &key.measured_sha256, &key.options_sha256})
    sqlite3_bind_text(s.stmt, i++, v->c_str(), static_cast<int>(v->size()), SQLITE_TRANSIENT);
  return One(s);
}

std::optional<HistoryRecord> SqliteStore::LatestInFolder(const std::string& output_dir) {
  Statement s;
  Prepare(s, Str("SELECT ", SelectedColumns(),
                 " FROM checks WHERE output_dir = ?1 ORDER BY id DESC LIMIT 1"));
  sqlite3_bind_text(s.stmt, 1, output_dir.c_str(), static_cast<int>(output_dir.size()),
                    SQLITE_TRANSIENT);
  return One(s);
}

size_t SqliteStore::Count() {
  Statement s;
  Prepare(s, "SELECT COUNT(*) FROM checks");
  if (sqlite3_step(s.stmt) != SQLITE_ROW) Fail("cannot count the history");
  return static_cast<size_t>(sqlite3_column_int64(s.stmt, 0));
}

std::vector<HistoryRecord> SqliteStore::All() {
  Statement s;
  Prepare(s, Str("SELECT ", SelectedColumns(), " FROM checks ORDER BY id"));
  std::vector<HistoryRecord> rows;
  int rc;
  while ((rc = sqlite3_step(s.stmt)) == SQLITE_ROW) rows.push_back(Row(s));
  if (rc != SQLITE_DONE) Fail("cannot read the history");
  return rows;
}

}  // namespace

namespace history_internal {

UserInfo FindUserInfo(const std::string& url) {
  UserInfo u;
  const size_t scheme = url.find("://");
  if (scheme == std::string::npos) return u;
  const size_t from = scheme + 3;
  const size_t slash = std::min(url.find('/', from), url.size());
  const size_t at = slash > from ? url.rfind('@', slash - 1) : std::string::npos;
  if (at != std::string::npos && at >= from) u.begin = from, u.at = at;
  return u;
}

std::string UrlForLibpq(const std::string& url) {
  const UserInfo u = FindUserInfo(url);
  if (!u.Present()) return url;
  std::string out = url.substr(0, u.begin);
  for (size_t i = u.begin; i < u.at; ++i) out += url[i] == '@' ? std::string("%40") : std::string(1, url[i]);
  return out + url.substr(u.at);
}

}  // namespace history_internal

bool IsDatabaseUrl(const std::string& location) {
  return location.rfind("postgresql://", 0) == 0 || location.rfind("postgres://", 0) == 0;
}

std::string MaskedLocation(const std::string& location) {
  if (!IsDatabaseUrl(location)) return location;
  std::string out = location;
  // The whole user information: a user name may be a password typed in the wrong place.
  const UserInfo u = FindUserInfo(out);
  if (u.Present()) out.replace(u.begin, u.at - u.begin, "***");
  // A password=... parameter (libpq takes any connection keyword there).
  for (size_t i = out.find('?', u.Present() ? u.begin + 3 : 0); i != std::string::npos;) {
    ++i;
    size_t stop = out.find('&', i);
    if (stop == std::string::npos) stop = out.size();
    if (out.compare(i, 9, "password=") == 0) {
      out.replace(i + 9, stop - i - 9, "***");
      stop = i + 12;
    }
    i = stop < out.size() ? stop : std::string::npos;
  }
  return out;
}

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
    r.mean_sphere_p95_dpt = result.power.stats.mean_sphere.p95_abs_dpt;
    r.cylinder_p95_dpt = result.power.stats.cylinder.p95_abs_dpt;
  }
  r.points_read = static_cast<long>(result.points_read);
  r.points_used = static_cast<long>(result.points_used);
  r.outliers = static_cast<long>(result.outliers);
  r.check_seconds = result.seconds;
  r.output_dir = output_dir.string();
  r.station = result.options.station;
  r.operator_name = result.options.operator_name;
  r.job = result.options.job;
  r.generator = result.options.generator;
  nlohmann::json figures = nlohmann::json::object();
  for (const auto& [name, value] : CheckFigureColumns(result))
    figures[name] = std::isfinite(value) ? nlohmann::json(value) : nlohmann::json();
  r.figures_json = figures.dump();
  return r;
}

struct History::Impl {
  std::filesystem::path location;  // masked
  std::unique_ptr<Store> store;
  mutable std::mutex mutex;
};

History::History(const std::filesystem::path& location, const HistoryOptions& options)
    : impl_(std::make_unique<Impl>()) {
  const std::string given = location.string();
  impl_->location = MaskedLocation(given);
  if (IsDatabaseUrl(given))
    impl_->store = OpenPostgres(given, options);
  else
    impl_->store = std::make_unique<SqliteStore>(
        location, options.read_only ? SqliteMode::kReader : SqliteMode::kWriter);
}

MigrationResult MigrateHistory(const std::filesystem::path& path) {
  if (IsDatabaseUrl(path.string()))
    throw InvalidInputError(Str(MaskedLocation(path.string()), ": a PostgreSQL history has one "
                                "schema version (", kSchemaVersion, "), made on first use: "
                                "nothing to migrate"));
  std::error_code ec;
  // SQLite would make a missing file, and take an empty one for an empty database.
  if (!std::filesystem::is_regular_file(path, ec))
    throw IoError(Str(path.string(), ": no such history database"));
  if (std::filesystem::file_size(path, ec) == 0)
    throw IoError(Str(path.string(), ": an empty file, not a history database"));
  SqliteStore store(path, SqliteMode::kMigrate);
  return {store.OpenedVersion(), kSchemaVersion, store.Count()};
}

History::~History() = default;
History::History(History&&) noexcept = default;
History& History::operator=(History&&) noexcept = default;

const std::filesystem::path& History::Path() const { return impl_->location; }

long long History::Record(const HistoryRecord& r) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->store->Record(r);
}

std::optional<HistoryRecord> History::Find(const HistoryKey& key) const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->store->Find(key);
}

std::optional<HistoryRecord> History::LatestInFolder(const std::string& output_dir) const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->store->LatestInFolder(output_dir);
}

size_t History::Count() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->store->Count();
}

std::vector<HistoryRecord> History::All() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->store->All();
}

}  // namespace lensqc::qc
