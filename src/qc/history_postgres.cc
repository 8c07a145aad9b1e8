// The PostgreSQL store of the history (libpq): many stations writing into one database. The
// schema is the SQLite one in PostgreSQL types; every row is inserted in its own transaction.
#include <libpq-fe.h>

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <optional>

#include "core/errors.h"
#include "core/log.h"
#include "qc/history_backend.h"

namespace lensqc::qc::history_internal {
namespace {

constexpr const char* kTable = R"sql(
CREATE TABLE IF NOT EXISTS checks (
  id BIGSERIAL PRIMARY KEY,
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
  rms_um DOUBLE PRECISION, pv_um DOUBLE PRECISION, min_um DOUBLE PRECISION,
  max_um DOUBLE PRECISION, mean_sphere_p95_dpt DOUBLE PRECISION,
  cylinder_p95_dpt DOUBLE PRECISION,
  points_read BIGINT NOT NULL, points_used BIGINT NOT NULL, outliers BIGINT NOT NULL,
  check_seconds DOUBLE PRECISION NOT NULL,
  output_dir TEXT NOT NULL,
  lensqc_version TEXT NOT NULL DEFAULT '',
  figures_json TEXT NOT NULL DEFAULT '{}',
  station TEXT NOT NULL DEFAULT '',
  operator_name TEXT NOT NULL DEFAULT '',
  job TEXT NOT NULL DEFAULT '',
  generator TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS checks_key ON checks (lens_id, design_sha256, measured_sha256,
  options_sha256);
CREATE INDEX IF NOT EXISTS checks_folder ON checks (output_dir);
CREATE TABLE IF NOT EXISTS lensqc_schema (version INTEGER NOT NULL);
)sql";

// Any number: the key of the advisory lock that makes the first-use setup one station's at a
// time (two stations starting together would otherwise both create the table).
constexpr long long kSetupLock = 7419190019;

// A parameter: text, or NULL.
using Param = std::optional<std::string>;

struct Result {
  PGresult* r = nullptr;
  ~Result() { PQclear(r); }
  Result() = default;
  Result(const Result&) = delete;
  Result& operator=(const Result&) = delete;
};

// Text PostgreSQL stores: valid UTF-8 without NUL as it is, anything else escaped ("\xNN") the
// same way every time, so that a folder written and looked up again still matches.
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

std::string NumberParam(double v) {
  char buf[64];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);  // shortest exact
  return std::string(buf, ec == std::errc() ? end : buf);
}

// "%41" -> "A": the password as libpq reads it from the URL.
std::string PercentDecoded(const std::string& s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size()) {
      int v = 0;
      const auto [end, ec] = std::from_chars(s.data() + i + 1, s.data() + i + 3, v, 16);
      if (ec == std::errc() && end == s.data() + i + 3) {
        out += static_cast<char>(v);
        i += 2;
        continue;
      }
    }
    out += s[i];
  }
  return out;
}

// Every password the URL carries (user:PASSWORD@ and password=...), raw and decoded.
std::vector<std::string> UrlPasswords(const std::string& url) {
  std::vector<std::string> out;
  const size_t from = url.find("://") + 3;
  size_t end = url.find_first_of("/?#", from);
  if (end == std::string::npos) end = url.size();
  const size_t at = end > from ? url.rfind('@', end - 1) : std::string::npos;
  if (at != std::string::npos && at >= from) {
    const size_t colon = url.find(':', from);
    if (colon != std::string::npos && colon < at) out.push_back(url.substr(colon + 1, at - colon - 1));
  }
  for (size_t i = url.find('?'); i != std::string::npos;) {
    ++i;
    size_t stop = url.find('&', i);
    if (stop == std::string::npos) stop = url.size();
    if (url.compare(i, 9, "password=") == 0) out.push_back(url.substr(i + 9, stop - i - 9));
    i = stop < url.size() ? stop : std::string::npos;
  }
  const size_t raw = out.size();
  for (size_t i = 0; i < raw; ++i) out.push_back(PercentDecoded(out[i]));
  return out;
}

class PostgresStore : public Store {
 public:
  explicit PostgresStore(const std::string& url);
  ~PostgresStore() override { PQfinish(conn_); }
  long long Record(const HistoryRecord& record) override;
  std::optional<HistoryRecord> Find(const HistoryKey& key) override;
  std::optional<HistoryRecord> LatestInFolder(const std::string& output_dir) override;
  size_t Count() override;
  std::vector<HistoryRecord> All() override;

 private:
  // libpq's message on one line, every known password replaced by "***".
  std::string Scrub(std::string m) const {
    for (const std::string& secret : secrets_) {
      if (secret.empty()) continue;
      for (size_t p = m.find(secret); p != std::string::npos; p = m.find(secret, p + 3))
        m.replace(p, secret.size(), "***");
    }
    // One line: libpq's line breaks and tabs become single blanks.
    std::string line;
    for (char c : m) {
      if (c == '\n' || c == '\r' || c == '\t') c = ' ';
      if (c != ' ' || (!line.empty() && line.back() != ' ')) line += c;
    }
    while (!line.empty() && line.back() == ' ') line.pop_back();
    return line;
  }
  [[noreturn]] void Fail(const std::string& what) const {
    throw IoError(Str(masked_, ": ", what, ": ", Scrub(PQerrorMessage(conn_))));
  }
  // Runs `sql` with text parameters; throws IoError unless the status is `expect`.
  void Exec(Result& out, const std::string& sql, const std::vector<Param>& params,
            ExecStatusType expect, const std::string& what) const {
    std::vector<std::string> texts;
    texts.reserve(params.size());
    std::vector<const char*> values;
    for (const Param& p : params) {
      texts.push_back(p ? StorableText(*p) : std::string());
      values.push_back(p ? texts.back().c_str() : nullptr);
    }
    out.r = PQexecParams(conn_, sql.c_str(), static_cast<int>(params.size()), nullptr,
                         values.data(), nullptr, nullptr, 0);
    if (PQresultStatus(out.r) != expect) Fail(what);
  }
  // A parameterless command (PQexec: it may hold several statements, as the schema does).
  void Command(const std::string& sql, const std::string& what) const {
    Result r;
    r.r = PQexec(conn_, sql.c_str());
    if (PQresultStatus(r.r) != PGRES_COMMAND_OK) Fail(what);
  }
  static HistoryRecord Row(const PGresult* r, int row) {
    auto null = [r, row](int i) { return PQgetisnull(r, row, i) != 0; };
    return RecordFromColumns(
        [r, row](int i) { return std::string(PQgetvalue(r, row, i)); },
        [r, row, null](int i) { return null(i) ? kUnset : std::strtod(PQgetvalue(r, row, i), nullptr); },
        [r, row, null](int i) { return null(i) ? 0LL : std::strtoll(PQgetvalue(r, row, i), nullptr, 10); });
  }
  std::optional<HistoryRecord> Latest(const std::string& where, const std::vector<Param>& params) {
    Result r;
    Exec(r, Str("SELECT ", SelectedColumns(), " FROM checks WHERE ", where,
                " ORDER BY id DESC LIMIT 1"),
         params, PGRES_TUPLES_OK, "cannot query the history");
    if (PQntuples(r.r) == 0) return std::nullopt;
    return Row(r.r, 0);
  }
  int SchemaVersion() const;
  void Setup();

  std::string masked_;
  std::vector<std::string> secrets_;
  PGconn* conn_ = nullptr;
};

PostgresStore::PostgresStore(const std::string& url) : masked_(MaskedLocation(url)) {
  secrets_ = UrlPasswords(url);
  if (const char* env = std::getenv("PGPASSWORD")) secrets_.push_back(env);
  conn_ = PQconnectdb(url.c_str());
  if (!conn_) throw IoError(masked_ + ": cannot connect: out of memory");
  // The password libpq used, wherever it came from (URL, PGPASSWORD, PGPASSFILE, ~/.pgpass).
  if (const char* used = PQpass(conn_)) secrets_.push_back(used);
  if (PQstatus(conn_) != CONNECTION_OK) Fail("cannot connect to the history database");
  // Notices ("relation already exists, skipping") go to the debug log, not to stderr.
  PQsetNoticeProcessor(
      conn_,
      [](void* self, const char* message) {
        LogDebug(static_cast<const PostgresStore*>(self)->masked_, ": ",
                 static_cast<const PostgresStore*>(self)->Scrub(message));
      },
      this);
  if (PQsetClientEncoding(conn_, "UTF8") != 0) Fail("cannot use UTF-8");
  if (SchemaVersion() != kSchemaVersion) Setup();
}

// 0 for a database without the history's tables. Reads only: a station whose user may not
// create tables opens a database that is already set up.
int PostgresStore::SchemaVersion() const {
  {
    // A query naming a missing table fails as it is parsed: ask for the table first.
    Result exists;
    Exec(exists, "SELECT to_regclass('lensqc_schema') IS NOT NULL", {}, PGRES_TUPLES_OK,
         "cannot read the history's schema version");
    if (std::string(PQgetvalue(exists.r, 0, 0)) != "t") return 0;
  }
  Result r;
  Exec(r, "SELECT COALESCE(MAX(version), 0) FROM lensqc_schema", {}, PGRES_TUPLES_OK,
       "cannot read the history's schema version");
  const int v = std::atoi(PQgetvalue(r.r, 0, 0));
  if (v > kSchemaVersion)
    throw IoError(Str(masked_, ": history schema version ", v,
                      " is newer than this lensqc understands (", kSchemaVersion, ")"));
  return v;
}

// First use: the tables in one transaction, one station at a time.
void PostgresStore::Setup() {
  Command("BEGIN", "cannot begin a transaction");
  try {
    Result lock;
    Exec(lock, "SELECT pg_advisory_xact_lock($1)", {std::to_string(kSetupLock)},
         PGRES_TUPLES_OK, "cannot lock the setup");
    Command(kTable, "cannot create the history tables (the user needs CREATE on the schema)");
    Result version;
    Exec(version, "SELECT COALESCE(MAX(version), 0) FROM lensqc_schema", {}, PGRES_TUPLES_OK,
         "cannot read the history's schema version");
    if (std::atoi(PQgetvalue(version.r, 0, 0)) == 0) {
      Result insert;
      Exec(insert, "INSERT INTO lensqc_schema (version) VALUES ($1)",
           {std::to_string(kSchemaVersion)}, PGRES_COMMAND_OK, "cannot set the schema version");
    }
    Command("COMMIT", "cannot commit the history tables");
  } catch (...) {
    PQclear(PQexec(conn_, "ROLLBACK"));
    throw;
  }
}

long long PostgresStore::Record(const HistoryRecord& record) {
  const std::vector<std::string>& names = RecordColumnNames();
  std::string columns, placeholders;
  for (size_t i = 0; i < names.size(); ++i) {
    columns += (i ? ", " : "") + names[i];
    placeholders += Str(i ? ", $" : "$", i + 1);
  }
  std::vector<Param> params;
  for (const ColumnValue& v : RecordColumnValues(record)) {
    if (const auto* t = std::get_if<std::string>(&v))
      params.emplace_back(*t);
    else if (const auto* d = std::get_if<double>(&v))
      params.push_back(std::isfinite(*d) ? Param(NumberParam(*d)) : std::nullopt);
    else
      params.emplace_back(std::to_string(std::get<long long>(v)));
  }
  // Its own transaction: the row is there whole or not at all. No retry after a lost
  // connection: the commit may have arrived, and a second insert would be a duplicate; the batch
  // stops and a rerun resumes from the rows that are there.
  Command("BEGIN", Str("cannot record lens '", record.key.lens_id, "'"));
  try {
    Result r;
    Exec(r, Str("INSERT INTO checks (", columns, ") VALUES (", placeholders, ") RETURNING id"),
         params, PGRES_TUPLES_OK, Str("cannot record lens '", record.key.lens_id, "'"));
    const long long id = std::strtoll(PQgetvalue(r.r, 0, 0), nullptr, 10);
    Command("COMMIT", Str("cannot record lens '", record.key.lens_id, "'"));
    return id;
  } catch (...) {
    PQclear(PQexec(conn_, "ROLLBACK"));
    throw;
  }
}

std::optional<HistoryRecord> PostgresStore::Find(const HistoryKey& key) {
  return Latest(
      "lens_id = $1 AND design_sha256 = $2 AND measured_sha256 = $3 AND options_sha256 = $4",
      {key.lens_id, key.design_sha256, key.measured_sha256, key.options_sha256});
}

std::optional<HistoryRecord> PostgresStore::LatestInFolder(const std::string& output_dir) {
  return Latest("output_dir = $1", {output_dir});
}

size_t PostgresStore::Count() {
  Result r;
  Exec(r, "SELECT COUNT(*) FROM checks", {}, PGRES_TUPLES_OK, "cannot count the history");
  return static_cast<size_t>(std::strtoull(PQgetvalue(r.r, 0, 0), nullptr, 10));
}

std::vector<HistoryRecord> PostgresStore::All() {
  Result r;
  Exec(r, Str("SELECT ", SelectedColumns(), " FROM checks ORDER BY id"), {}, PGRES_TUPLES_OK,
       "cannot read the history");
  std::vector<HistoryRecord> rows;
  for (int i = 0; i < PQntuples(r.r); ++i) rows.push_back(Row(r.r, i));
  return rows;
}

}  // namespace

std::unique_ptr<Store> OpenPostgres(const std::string& url) {
  return std::make_unique<PostgresStore>(url);
}

}  // namespace lensqc::qc::history_internal
