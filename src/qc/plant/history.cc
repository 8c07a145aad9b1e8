#include "qc/plant/history.h"

#include <sqlite3.h>

#include <charconv>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>

#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "qc/check/check_output.h"
#include "qc/plant/history_backend.h"

namespace lensqc::qc {
namespace history_internal {

namespace {

// A text column of the record: `field` read and written as it is.
Column Text(const char* name, std::string HistoryRecord::*field, const char* constraint,
            int since_version = 1) {
  return {name, ColumnType::kText, constraint, since_version,
          [field](const HistoryRecord& r) { return ColumnValue(r.*field); },
          [field, column = std::string(name)](HistoryRecord& r, const ColumnReader& row) {
            r.*field = row.text(column);
          }};
}

Column KeyText(const char* name, std::string HistoryKey::*field) {
  return {name, ColumnType::kText, "NOT NULL", 1,
          [field](const HistoryRecord& r) { return ColumnValue(r.key.*field); },
          [field, column = std::string(name)](HistoryRecord& r, const ColumnReader& row) {
            r.key.*field = row.text(column);
          }};
}

// A figure of the figures table as a column: a count an INTEGER NOT NULL, a figure every row
// has REAL NOT NULL (0 when NULL), any other real REAL (NULL: not determined).
Column FigureColumn(const FigureSpec& f) {
  const std::string name(f.name);
  const bool count = f.kind == FigureKind::kCount;
  const bool every_row = f.InEveryRow() || count;
  Column c{name, count ? ColumnType::kInteger : ColumnType::kReal, every_row ? "NOT NULL" : "",
           f.history_since_version, nullptr, nullptr};
  c.get = [name, count](const HistoryRecord& r) {
    const double v = r.figures.Get(name);
    return count ? ColumnValue(static_cast<long long>(v)) : ColumnValue(v);
  };
  c.set = [name, count, every_row](HistoryRecord& r, const ColumnReader& row) {
    double v = count ? static_cast<double>(row.integer(name)) : row.real(name);
    if (every_row && !std::isfinite(v)) v = 0;
    r.figures.Set(name, v);
  };
  return c;
}

std::vector<Column> MakeColumns() {
  using R = HistoryRecord;
  std::vector<Column> c = {
      KeyText("lens_id", &HistoryKey::lens_id),
      Text("started_utc", &R::started_utc, "NOT NULL"),
      Text("finished_utc", &R::finished_utc, "NOT NULL"),
      Text("design_path", &R::design_path, "NOT NULL"),
      KeyText("design_sha256", &HistoryKey::design_sha256),
      Text("measured_path", &R::measured_path, "NOT NULL"),
      KeyText("measured_sha256", &HistoryKey::measured_sha256),
      Text("options_json", &R::options_json, "NOT NULL"),
      KeyText("options_sha256", &HistoryKey::options_sha256),
      {"verdict", ColumnType::kText, "NOT NULL", 1,
       [](const R& r) { return ColumnValue(std::string(ToString(r.verdict))); },
       [](R& r, const ColumnReader& row) { r.verdict = VerdictFromString(row.text("verdict")); }},
      Text("reason", &R::reason, "NOT NULL")};
  for (const FigureSpec* f : FiguresOffered(kInHistoryColumn)) c.push_back(FigureColumn(*f));
  c.push_back(Text("output_dir", &R::output_dir, "NOT NULL"));
  c.push_back(Text("lensqc_version", &R::lensqc_version, "NOT NULL DEFAULT ''", 2));
  c.push_back(Text("design_geometry_sha256", &R::design_geometry_sha256, "NOT NULL DEFAULT ''", 5));
  c.push_back({"figures_json", ColumnType::kText, "NOT NULL DEFAULT '{}'", 3,
               [](const R& r) {
                 return ColumnValue(r.figures_json.empty() ? std::string("{}") : r.figures_json);
               },
               [](R& r, const ColumnReader& row) {
                 r.figures_json = row.text("figures_json");
                 if (r.figures_json.empty()) r.figures_json = "{}";
               }});
  c.push_back(Text("station", &R::station, "NOT NULL DEFAULT ''", 4));
  c.push_back(Text("operator_name", &R::operator_name, "NOT NULL DEFAULT ''", 4));
  c.push_back(Text("job", &R::job, "NOT NULL DEFAULT ''", 4));
  c.push_back(Text("generator", &R::generator, "NOT NULL DEFAULT ''", 4));
  c.push_back({"outputs_json", ColumnType::kText, "NOT NULL DEFAULT '{}'", 6,
               [](const R& r) {
                 return ColumnValue(r.outputs_json.empty() ? std::string("{}") : r.outputs_json);
               },
               [](R& r, const ColumnReader& row) {
                 r.outputs_json = row.text("outputs_json");
                 if (r.outputs_json.empty()) r.outputs_json = "{}";
               }});
  c.push_back({"chain_schema", ColumnType::kInteger, "NOT NULL DEFAULT 0", 6,
               [](const R& r) { return ColumnValue(static_cast<long long>(r.chain_schema)); },
               [](R& r, const ColumnReader& row) {
                 r.chain_schema = static_cast<int>(row.integer("chain_schema"));
               }});
  c.push_back(Text("prev_sha256", &R::prev_sha256, "NOT NULL DEFAULT ''", 6));
  c.push_back(Text("row_sha256", &R::row_sha256, "NOT NULL DEFAULT ''", 6));
  return c;
}

}  // namespace

const std::vector<Column>& HistoryColumns() {
  static const std::vector<Column> columns = MakeColumns();
  return columns;
}

std::string ColumnDefinition(const Column& c, Backend b) {
  const bool pg = b == Backend::kPostgres;
  const char* type = c.type == ColumnType::kText ? "TEXT"
                     : c.type == ColumnType::kReal ? (pg ? "DOUBLE PRECISION" : "REAL")
                                                   : (pg ? "BIGINT" : "INTEGER");
  return c.constraint.empty() ? Str(c.name, " ", type) : Str(c.name, " ", type, " ", c.constraint);
}

std::string AddedColumnsSql(int from_version, Backend b) {
  std::string out;
  for (const Column& c : HistoryColumns())
    if (c.since_version > from_version)
      out += Str("ALTER TABLE checks ADD COLUMN ", b == Backend::kPostgres ? "IF NOT EXISTS " : "",
                 ColumnDefinition(c, b), ";\n");
  return out;
}

std::string TableDefinition(Backend b) {
  std::string out = b == Backend::kPostgres ? "id BIGSERIAL PRIMARY KEY" : "id INTEGER PRIMARY KEY";
  for (const Column& c : HistoryColumns()) out += ",\n  " + ColumnDefinition(c, b);
  return out;
}

// The key lookup and the folder lookup of a batch's skip test stay fast with many rows.
const char* const kIndexes =
    "CREATE INDEX IF NOT EXISTS checks_key ON checks (lens_id, design_sha256, measured_sha256, "
    "options_sha256);\n"
    "CREATE INDEX IF NOT EXISTS checks_folder ON checks (output_dir);\n";

std::string SelectedColumns() {
  std::string out;
  for (const Column& c : HistoryColumns()) out += c.name + ", ";
  return out + "id";
}

std::string StorableText(const std::string& s) {
  bool ok = s.find('\0') == std::string::npos;
  for (size_t i = 0; ok && i < s.size();) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    const size_t n = c < 0x80 ? 1 : (c >> 5) == 0x6 ? 2 : (c >> 4) == 0xe ? 3 : (c >> 3) == 0x1e ? 4 : 0;
    ok = n > 0 && i + n <= s.size();
    for (size_t k = 1; ok && k < n; ++k) ok = (static_cast<unsigned char>(s[i + k]) >> 6) == 0x2;
    i += n;
  }
  return ok ? s : PrintableText(s);
}

std::string ExactNumber(double v) {
  if (v == 0) return "0";  // SQLite keeps an integral real as an integer: -0 reads back as 0
  char buf[64];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);  // shortest exact
  return std::string(buf, ec == std::errc() ? end : buf);
}

namespace {

ColumnValue Stored(ColumnValue v) {
  if (auto* t = std::get_if<std::string>(&v)) *t = StorableText(*t);
  if (auto* d = std::get_if<double>(&v); d && !std::isfinite(*d)) *d = kUnset;
  return v;
}

}  // namespace

StoredRow StoredRowOf(const HistoryRecord& record) {
  StoredRow row;
  for (const Column& c : HistoryColumns()) row.push_back(Stored(c.get(record)));
  return row;
}

StoredRow StoredRowOf(const ColumnReader& in) {
  StoredRow row;
  for (const Column& c : HistoryColumns())
    row.push_back(Stored(c.type == ColumnType::kText   ? ColumnValue(in.text(c.name))
                         : c.type == ColumnType::kReal ? ColumnValue(in.real(c.name))
                                                       : ColumnValue(in.integer(c.name))));
  return row;
}

size_t ColumnIndex(const std::string& name) {
  const std::vector<Column>& columns = HistoryColumns();
  for (size_t i = 0; i < columns.size(); ++i)
    if (columns[i].name == name) return i;
  throw IoError(Str("history: no column '", name, "'"));
}

std::string RowContent(long long id, const StoredRow& row) {
  const std::vector<Column>& columns = HistoryColumns();
  const long long schema = std::get<long long>(row.at(ColumnIndex("chain_schema")));
  // Keys sorted (nlohmann's object), reals as exact text: the same bytes in any store.
  nlohmann::json content = {{"format", "lensqc-history-row/1"}, {"id", id}};
  for (size_t i = 0; i < columns.size(); ++i) {
    if (columns[i].since_version > schema || columns[i].name == "row_sha256") continue;
    const ColumnValue& v = row.at(i);
    if (const auto* t = std::get_if<std::string>(&v))
      content[columns[i].name] = *t;
    else if (const auto* d = std::get_if<double>(&v))
      content[columns[i].name] = std::isfinite(*d) ? nlohmann::json(ExactNumber(*d)) : nlohmann::json();
    else
      content[columns[i].name] = std::get<long long>(v);
  }
  return content.dump();
}

void ChainRow(long long id, const std::string& prev_sha256, StoredRow& row) {
  row.at(ColumnIndex("chain_schema")) = static_cast<long long>(kSchemaVersion);
  row.at(ColumnIndex("prev_sha256")) = prev_sha256;
  row.at(ColumnIndex("row_sha256")) = Sha256Hex(RowContent(id, row));
}

ChainVerification VerifyRows(const std::vector<std::pair<long long, StoredRow>>& rows) {
  const size_t lens = ColumnIndex("lens_id"), prev = ColumnIndex("prev_sha256"),
               hash = ColumnIndex("row_sha256"), schema = ColumnIndex("chain_schema");
  auto text = [](const StoredRow& r, size_t i) { return std::get<std::string>(r.at(i)); };
  ChainVerification v;
  std::map<std::string, long long> seen;  // hash -> id of the rows verified so far
  for (size_t k = 0; k < rows.size(); ++k) {
    const auto& [id, row] = rows[k];
    auto broken = [&](std::string problem, long long at) {
      v.intact = false;
      v.row_id = at;
      v.problem = std::move(problem);
      for (const auto& [i, r] : rows)
        if (i == at) v.lens_id = text(r, lens);
      return v;
    };
    if (std::get<long long>(row.at(schema)) == 0)
      return broken(Str("row ", id, " has no chain hash (it was inserted by something other "
                        "than lensqc, or its hash was removed)"), id);
    if (Sha256Hex(RowContent(id, row)) != text(row, hash))
      return broken(Str("row ", id, " was changed after it was recorded (its content no longer "
                        "matches its hash)"), id);
    if (text(row, prev) != v.head_sha256) {
      // This row's link is broken. It was inserted between two rows when the next one follows
      // the row before it; it names an earlier row: it, or the rows between, are out of order;
      // it names no row: the row it follows is gone.
      if (k + 1 < rows.size() && text(rows[k + 1].second, prev) == v.head_sha256)
        return broken(Str("row ", id, " was inserted out of order (the row after it follows "
                          "the row before it)"), id);
      if (const auto it = seen.find(text(row, prev)); it != seen.end())
        return broken(Str("row ", id, " is out of order: it follows row ", it->second,
                          ", not row ", rows[k - 1].first, " before it (row ", id, ", or the rows "
                          "after row ", it->second, ", were inserted out of order)"), id);
      return broken(Str("the row before row ", id, " was deleted, or changed and its hash made "
                        "again (row ", id, " follows a row that is not in the history)"), id);
    }
    v.head_sha256 = text(row, hash);
    seen[v.head_sha256] = id;
    ++v.rows;
  }
  return v;
}

const char* const kDispositionColumns =
    "check_id, check_sha256, lens_id, decision, reason, operator_name, decided_utc, "
    "lensqc_version, prev_sha256, row_sha256";

std::string DispositionsTableSql(Backend b) {
  const bool pg = b == Backend::kPostgres;
  std::string columns;
  for (const char* text : {"check_sha256", "lens_id", "decision", "reason", "operator_name",
                           "decided_utc", "lensqc_version", "prev_sha256", "row_sha256"})
    columns += Str(",\n  ", text, " TEXT NOT NULL");
  return Str("CREATE TABLE IF NOT EXISTS dispositions (\n  id ",
             pg ? "BIGSERIAL PRIMARY KEY" : "INTEGER PRIMARY KEY", ",\n  check_id ",
             pg ? "BIGINT" : "INTEGER", " NOT NULL", columns,
             "\n);\nCREATE INDEX IF NOT EXISTS dispositions_check ON dispositions (check_id);\n");
}

Disposition DispositionFromColumns(const ColumnReader& in) {
  Disposition d;
  d.row_id = in.integer("id");
  d.check_id = in.integer("check_id");
  d.check_sha256 = in.text("check_sha256");
  d.lens_id = in.text("lens_id");
  try {
    d.decision = DecisionFromString(in.text("decision"));
  } catch (const InvalidInputError& e) {
    throw IoError(Str("history: disposition ", d.row_id, ": ", e.what(),
                      " (changed behind lensqc's back?)"));
  }
  d.reason = in.text("reason");
  d.operator_name = in.text("operator_name");
  d.decided_utc = in.text("decided_utc");
  d.lensqc_version = in.text("lensqc_version");
  d.prev_sha256 = in.text("prev_sha256");
  d.row_sha256 = in.text("row_sha256");
  return d;
}

std::vector<ColumnValue> DispositionValues(const Disposition& d) {
  std::vector<ColumnValue> v = {d.check_id};
  for (const std::string* t : {&d.check_sha256, &d.lens_id})
    v.emplace_back(StorableText(*t));
  v.emplace_back(std::string(ToString(d.decision)));
  for (const std::string* t : {&d.reason, &d.operator_name, &d.decided_utc, &d.lensqc_version,
                               &d.prev_sha256, &d.row_sha256})
    v.emplace_back(StorableText(*t));
  return v;
}

std::string DispositionContent(const Disposition& d) {
  const std::vector<ColumnValue> v = DispositionValues(d);
  nlohmann::json content = {{"format", "lensqc-disposition/1"}, {"id", d.row_id},
                            {"check_id", d.check_id}};
  const char* names[] = {"check_sha256", "lens_id", "decision", "reason", "operator_name",
                         "decided_utc", "lensqc_version", "prev_sha256"};  // row_sha256 aside
  for (size_t i = 0; i < std::size(names); ++i) content[names[i]] = std::get<std::string>(v[i + 1]);
  return content.dump();
}

void ChainDisposition(long long id, const std::string& prev, Disposition& d) {
  d.row_id = id;
  d.prev_sha256 = prev;
  d.row_sha256 = Sha256Hex(DispositionContent(d));
}

namespace {

// The dispositions' chain walked after the rows' (`row_hashes`: id -> hash of every row).
void VerifyDispositions(const std::vector<Disposition>& dispositions,
                        const std::map<long long, std::string>& row_hashes, ChainVerification& v) {
  std::string head;
  for (const Disposition& d : dispositions) {
    std::string problem;
    const auto row = row_hashes.find(d.check_id);
    if (Sha256Hex(DispositionContent(d)) != d.row_sha256)
      problem = Str("disposition ", d.row_id, " was changed after it was recorded");
    else if (d.prev_sha256 != head)
      problem = Str("disposition ", d.row_id, " does not follow the disposition before it (one "
                    "was deleted, or it was inserted out of order)");
    else if (row == row_hashes.end() || row->second != d.check_sha256)
      problem = Str("disposition ", d.row_id, " decides on row ", d.check_id,
                    ", which is not in the history as it was decided on");
    if (!problem.empty()) {
      v.intact = false;
      v.row_id = d.row_id;
      v.lens_id = d.lens_id;
      v.problem = problem;
      return;
    }
    head = d.row_sha256;
    ++v.dispositions;
  }
  v.dispositions_head_sha256 = head;
}

}  // namespace

HistoryRecord RecordFromColumns(const ColumnReader& row) {
  HistoryRecord r;
  for (const Column& c : HistoryColumns()) c.set(r, row);
  r.row_id = row.integer("id");
  return r;
}

}  // namespace history_internal

namespace {

using namespace history_internal;

// The most milliseconds a writer waits for another process's lock on an SQLite history (its
// transactions are single inserts, a migration the longest).
constexpr int kBusyTimeoutMs = 30000;

// The version 1 columns, all kept by the migration (the later ones take their defaults).
std::string Version1Columns() {
  std::string out = "id";
  for (const Column& c : HistoryColumns())
    if (c.since_version == 1) out += ", " + c.name;
  return out;
}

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
  std::vector<std::pair<long long, StoredRow>> StoredRows() override;
  long long RecordDisposition(const Disposition& d) override;
  std::vector<Disposition> Dispositions() override;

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
  void UseWal();  // the file in WAL mode, waiting for a second opener's conversion
  // A row read by column name (the statement's own names, not positions); valid while the
  // statement is on that row.
  static ColumnReader Reader(Statement& s) {
    sqlite3_stmt* st = s.stmt;
    auto at = std::make_shared<std::map<std::string, int>>();
    for (int i = 0; i < sqlite3_column_count(st); ++i) (*at)[sqlite3_column_name(st, i)] = i;
    auto index = [at](const std::string& name) {
      const auto it = at->find(name);
      if (it == at->end()) throw IoError(Str("history: the query has no column '", name, "'"));
      return it->second;
    };
    ColumnReader row;
    row.text = [st, index](const std::string& name) {
      const unsigned char* t = sqlite3_column_text(st, index(name));
      return t ? std::string(reinterpret_cast<const char*>(t)) : std::string();
    };
    row.real = [st, index](const std::string& name) {
      const int i = index(name);
      return sqlite3_column_type(st, i) == SQLITE_NULL ? kUnset : sqlite3_column_double(st, i);
    };
    row.integer = [st, index](const std::string& name) {
      return static_cast<long long>(sqlite3_column_int64(st, index(name)));
    };
    return row;
  }
  static HistoryRecord Row(Statement& s) { return RecordFromColumns(Reader(s)); }
  static void Bind(Statement& s, int at, const ColumnValue& value) {
    if (const auto* t = std::get_if<std::string>(&value))
      sqlite3_bind_text(s.stmt, at, t->c_str(), static_cast<int>(t->size()), SQLITE_TRANSIENT);
    else if (const auto* d = std::get_if<double>(&value))
      std::isfinite(*d) ? sqlite3_bind_double(s.stmt, at, *d) : sqlite3_bind_null(s.stmt, at);
    else
      sqlite3_bind_int64(s.stmt, at, std::get<long long>(value));
  }
  // The latest row's id and hash in `table` (0 and "" when empty).
  std::pair<long long, std::string> Head(const char* table = "checks") const {
    Statement s;
    Prepare(s, Str("SELECT id, row_sha256 FROM ", table, " ORDER BY id DESC LIMIT 1"));
    const int rc = sqlite3_step(s.stmt);
    if (rc == SQLITE_DONE) return {0, ""};
    if (rc != SQLITE_ROW) Fail("cannot read the history's latest row");
    const unsigned char* h = sqlite3_column_text(s.stmt, 1);
    return {sqlite3_column_int64(s.stmt, 0), h ? reinterpret_cast<const char*>(h) : ""};
  }
  void ChainExistingRows();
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
  sqlite3_busy_timeout(db_, kBusyTimeoutMs);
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
  UseWal();
  Exec("PRAGMA synchronous=FULL");
  if (v < kSchemaVersion) Migrate();
}

void SqliteStore::UseWal() {
  // The conversion needs the file to itself, and SQLite runs no busy handler for it: a second
  // station opening a new history at the same moment got "database is locked" at once (issue
  // 32). WAL is the file's own lasting mode, so once any process converted it there is nothing
  // to do; until then the conversion is tried again with a growing pause, within the same
  // budget as every other wait for the lock.
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::milliseconds(kBusyTimeoutMs);
  for (int pause_ms = 2;; pause_ms = std::min(2 * pause_ms, 100)) {
    for (const char* sql : {"PRAGMA journal_mode", "PRAGMA journal_mode=WAL"}) {
      Statement s;
      if (sqlite3_prepare_v2(db_, sql, -1, &s.stmt, nullptr) != SQLITE_OK) break;
      const int rc = sqlite3_step(s.stmt);
      if (rc == SQLITE_ROW) {
        const unsigned char* mode = sqlite3_column_text(s.stmt, 0);
        if (mode && AsciiLower(reinterpret_cast<const char*>(mode)) == "wal") return;
      } else if ((rc & 0xff) != SQLITE_BUSY && (rc & 0xff) != SQLITE_LOCKED) {
        Fail("cannot switch the history to WAL");
      }
    }
    if (std::chrono::steady_clock::now() >= give_up)
      throw IoError(Str(path_.string(), ": cannot switch the history to WAL within ",
                        kBusyTimeoutMs / 1000, " s: the database is locked by another process, "
                        "or its file system cannot share memory between processes"));
    std::this_thread::sleep_for(std::chrono::milliseconds(pause_ms));
  }
}

void SqliteStore::Migrate() {
  // One transaction: a second process opening the database at the same time waits, then sees
  // the new version; a failure leaves the old one untouched.
  Exec("BEGIN IMMEDIATE");
  try {
    const bool has_table = HasTable();
    const int now = UserVersion();  // read again inside the transaction: another may have migrated
    if (now < kSchemaVersion) {
      const std::string table = TableDefinition(Backend::kSqlite);
      if (has_table && now >= 2) {
        // Versions 2 and up lack only columns: each added in place (with its default), every
        // row kept.
        const std::string added = AddedColumnsSql(now, Backend::kSqlite);
        if (!added.empty()) Exec(added.c_str());
      } else if (has_table) {
        // Version 1 (or an unversioned table of the same columns): SQLite cannot drop a UNIQUE
        // constraint, so the rows move to a new table with their ids.
        const std::string v1 = Version1Columns();
        Exec(Str("CREATE TABLE checks_new (", table, ");").c_str());
        Exec(Str("INSERT INTO checks_new (", v1, ") SELECT ", v1, " FROM checks ORDER BY id;")
                 .c_str());
        Exec("DROP TABLE checks; ALTER TABLE checks_new RENAME TO checks;");
      } else {
        Exec(Str("CREATE TABLE checks (", table, ");").c_str());
      }
      Exec(kIndexes);
      Exec(DispositionsTableSql(Backend::kSqlite).c_str());
      if (now < 6) ChainExistingRows();  // the chain starts at this migration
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
  const std::vector<Column>& columns = HistoryColumns();
  std::string names = "id", params = "?1";
  for (size_t i = 0; i < columns.size(); ++i) {
    names += ", " + columns[i].name;
    params += Str(", ?", i + 2);
  }
  // A plain insert: the history is append-only, a re-check of the same key is a row of its own.
  Prepare(s, Str("INSERT INTO checks (", names, ") VALUES (", params, ")"));
  StoredRow row = StoredRowOf(r);
  // One transaction, the write lock held from its start (IMMEDIATE: one writer at a time, the
  // others wait for it): the latest row read, this one chained to it and inserted, whole or not
  // at all. It lasts one read and one insert; the check itself ran before.
  Exec("BEGIN IMMEDIATE");
  try {
    const auto [last_id, last_hash] = Head();
    const long long id = last_id + 1;
    ChainRow(id, last_hash, row);
    Bind(s, 1, id);
    for (size_t i = 0; i < row.size(); ++i) Bind(s, static_cast<int>(i + 2), row[i]);
    if (sqlite3_step(s.stmt) != SQLITE_DONE)
      throw IoError(Str(path_.string(), ": cannot record lens '", r.key.lens_id, "': ",
                        sqlite3_errmsg(db_)));
    Exec("COMMIT");
    return id;
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

std::vector<std::pair<long long, StoredRow>> SqliteStore::StoredRows() {
  Statement s;
  Prepare(s, Str("SELECT ", SelectedColumns(), " FROM checks ORDER BY id"));
  std::vector<std::pair<long long, StoredRow>> rows;
  int rc;
  while ((rc = sqlite3_step(s.stmt)) == SQLITE_ROW) {
    const ColumnReader in = Reader(s);
    rows.emplace_back(in.integer("id"), StoredRowOf(in));
  }
  if (rc != SQLITE_DONE) Fail("cannot read the history");
  return rows;
}

long long SqliteStore::RecordDisposition(const Disposition& d) {
  Statement s;
  Prepare(s, Str("INSERT INTO dispositions (id, ", kDispositionColumns,
                 ") VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)"));
  Exec("BEGIN IMMEDIATE");  // one writer at a time, as Record
  try {
    {
      Statement c;
      Prepare(c, "SELECT row_sha256 FROM checks WHERE id = ?1");
      Bind(c, 1, d.check_id);
      const unsigned char* h = sqlite3_step(c.stmt) == SQLITE_ROW ? sqlite3_column_text(c.stmt, 0) : nullptr;
      if (!h || reinterpret_cast<const char*>(h) != d.check_sha256)
        throw InvalidInputError(Str(path_.string(), ": no row ", d.check_id, " with hash ",
                                    d.check_sha256, " to decide on"));
    }
    const auto [last_id, last_hash] = Head("dispositions");
    Disposition x = d;
    ChainDisposition(last_id + 1, last_hash, x);
    Bind(s, 1, x.row_id);
    const std::vector<ColumnValue> values = DispositionValues(x);
    for (size_t i = 0; i < values.size(); ++i) Bind(s, static_cast<int>(i + 2), values[i]);
    if (sqlite3_step(s.stmt) != SQLITE_DONE)
      throw IoError(Str(path_.string(), ": cannot record the disposition of lens '", d.lens_id,
                        "': ", sqlite3_errmsg(db_)));
    Exec("COMMIT");
    return x.row_id;
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
}

std::vector<Disposition> SqliteStore::Dispositions() {
  Statement s;
  Prepare(s, Str("SELECT id, ", kDispositionColumns, " FROM dispositions ORDER BY id"));
  std::vector<Disposition> out;
  int rc;
  while ((rc = sqlite3_step(s.stmt)) == SQLITE_ROW) out.push_back(DispositionFromColumns(Reader(s)));
  if (rc != SQLITE_DONE) Fail("cannot read the dispositions");
  return out;
}

// Migration to schema 6: the rows there, in id order, each chained to the one before.
void SqliteStore::ChainExistingRows() {
  std::string prev;
  for (auto& [id, row] : StoredRows()) {
    ChainRow(id, prev, row);
    Statement u;
    Prepare(u, "UPDATE checks SET chain_schema = ?1, prev_sha256 = ?2, row_sha256 = ?3 WHERE id = ?4");
    Bind(u, 1, row[ColumnIndex("chain_schema")]);
    Bind(u, 2, row[ColumnIndex("prev_sha256")]);
    Bind(u, 3, row[ColumnIndex("row_sha256")]);
    Bind(u, 4, id);
    if (sqlite3_step(u.stmt) != SQLITE_DONE) Fail("cannot chain the history's rows");
    prev = std::get<std::string>(row[ColumnIndex("row_sha256")]);
  }
}

std::optional<HistoryRecord> SqliteStore::Find(const HistoryKey& key) {
  Statement s;
  Prepare(s, Str("SELECT ", SelectedColumns(),
                 " FROM checks WHERE lens_id = ?1 AND design_sha256 = ?2 AND "
                 "measured_sha256 = ?3 AND options_sha256 = ?4 ORDER BY id DESC LIMIT 1"));
  int i = 1;
  for (const std::string* v :
       {&key.lens_id, &key.design_sha256, &key.measured_sha256, &key.options_sha256})
    Bind(s, i++, StorableText(*v));  // as Record stored it
  return One(s);
}

std::optional<HistoryRecord> SqliteStore::LatestInFolder(const std::string& output_dir) {
  Statement s;
  Prepare(s, Str("SELECT ", SelectedColumns(),
                 " FROM checks WHERE output_dir = ?1 ORDER BY id DESC LIMIT 1"));
  Bind(s, 1, StorableText(output_dir));  // as Record stored it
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
  r.design_geometry_sha256 = result.design_geometry_sha256;
  r.options_json = options_json;
  r.verdict = result.verdict;
  r.reason = result.reason;
  r.figures = HistoryFigureValues(result);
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

InitResult InitHistory(const std::filesystem::path& location, const HistoryRoles& roles,
                       const HistoryOptions& options) {
  if (IsDatabaseUrl(location.string())) return InitPostgres(location.string(), roles, options);
  InitResult r;
  r.rows = History(location, options).Count();
  return r;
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

ChainVerification History::VerifyChain() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  const std::vector<std::pair<long long, StoredRow>> rows = impl_->store->StoredRows();
  ChainVerification v = VerifyRows(rows);
  if (!v.intact) return v;
  std::map<long long, std::string> hashes;
  const size_t hash = ColumnIndex("row_sha256");
  for (const auto& [id, row] : rows) hashes[id] = std::get<std::string>(row[hash]);
  VerifyDispositions(impl_->store->Dispositions(), hashes, v);
  return v;
}

long long History::RecordDisposition(const Disposition& d) {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->store->RecordDisposition(d);
}

std::vector<Disposition> History::Dispositions() const {
  std::lock_guard<std::mutex> lock(impl_->mutex);
  return impl_->store->Dispositions();
}

const char* ToString(Decision d) {
  switch (d) {
    case Decision::kAccept: return "accept";
    case Decision::kReject: return "reject";
    case Decision::kRecheck: return "recheck";
  }
  return "recheck";
}

Decision DecisionFromString(const std::string& text) {
  for (Decision d : {Decision::kAccept, Decision::kReject, Decision::kRecheck})
    if (text == ToString(d)) return d;
  throw InvalidInputError(Str("decision '", PrintableText(text), "' is none of accept, reject, recheck"));
}

std::string OutputFileHashes(const std::filesystem::path& dir) {
  nlohmann::json hashes = nlohmann::json::object();
  std::error_code ec;
  for (const std::filesystem::path& p : CheckOutputPaths(dir))
    if (std::filesystem::is_regular_file(p, ec)) hashes[p.filename().string()] = Sha256File(p);
  return hashes.dump();
}

}  // namespace lensqc::qc
