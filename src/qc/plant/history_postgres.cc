// The PostgreSQL store of the history (libpq): many stations writing into one database. The
// schema is the SQLite one (history_backend.h's columns) in PostgreSQL types; every row is
// inserted in its own transaction.
#include <dlfcn.h>
#include <libpq-fe.h>
#include <poll.h>

#include <algorithm>
#include <cctype>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <set>
#include <thread>

#include "core/errors.h"
#include "core/log.h"
#include "qc/plant/history_backend.h"

namespace lensqc::qc::history_internal {
namespace {

// The tables of first use: the schema the SQLite store has (history.cc), in PostgreSQL types,
// and the schema version.
std::string TableSql() {
  return Str("CREATE TABLE IF NOT EXISTS checks (\n  ", TableDefinition(Backend::kPostgres),
             "\n);\n", kIndexes, DispositionsTableSql(Backend::kPostgres),
             "CREATE TABLE IF NOT EXISTS lensqc_schema (version INTEGER NOT NULL);\n");
}

// Any number: the key of the advisory lock that makes the first-use setup one station's at a
// time (two stations starting together would otherwise both create the table).
constexpr long long kSetupLock = 7419190019;
// The chain's: one writer at a time from reading the latest row to the commit of the next.
constexpr long long kChainLock = 7419190032;

// libpq, loaded on the first use of a PostgreSQL history (dlopen), not by every lensqc process:
// linked, it brought twenty more libraries (OpenSSL, Kerberos, LDAP, GnuTLS, ...) into every
// process's start and into the search of each of its symbol lookups, some 10 ms of a tactile
// check that never touches a database.
#define LENSQC_LIBPQ_FUNCTIONS(X) \
  X(PQclear) \
  X(PQconnectPoll) \
  X(PQconnectStartParams) \
  X(PQconninfo) \
  X(PQconninfoFree) \
  X(PQconsumeInput) \
  X(PQerrorMessage) \
  X(PQfinish) \
  X(PQfnumber) \
  X(PQgetResult) \
  X(PQgetisnull) \
  X(PQgetvalue) \
  X(PQhost) \
  X(PQisBusy) \
  X(PQntuples) \
  X(PQpass) \
  X(PQport) \
  X(PQresultStatus) \
  X(PQsendQuery) \
  X(PQsendQueryParams) \
  X(PQsetNoticeProcessor) \
  X(PQsocket) \
  X(PQstatus)

struct Libpq {
#define LENSQC_LIBPQ_POINTER(name) decltype(&::name) name = nullptr;
  LENSQC_LIBPQ_FUNCTIONS(LENSQC_LIBPQ_POINTER)
#undef LENSQC_LIBPQ_POINTER
};

// The library's functions; throws IoError (once per attempt) where libpq cannot be loaded.
const Libpq& Pq() {
  static const Libpq pq = [] {
    void* lib = ::dlopen("libpq.so.5", RTLD_NOW | RTLD_LOCAL);
    if (!lib)
      throw IoError(Str("a PostgreSQL history needs libpq (libpq.so.5, Debian package libpq5): ",
                        ::dlerror()));
    Libpq loaded;
#define LENSQC_LIBPQ_LOAD(name)                                                              \
  loaded.name = reinterpret_cast<decltype(&::name)>(::dlsym(lib, #name));                    \
  if (!loaded.name) throw IoError("libpq.so.5 lacks " #name " (too old a libpq?)");
    LENSQC_LIBPQ_FUNCTIONS(LENSQC_LIBPQ_LOAD)
#undef LENSQC_LIBPQ_LOAD
    return loaded;  // the library stays loaded for the process's life
  }();
  return pq;
}

// A parameter: text, or NULL.
using Param = std::optional<std::string>;

struct Result {
  PGresult* r = nullptr;
  ~Result() { Pq().PQclear(r); }
  Result() = default;
  Result(const Result&) = delete;
  Result& operator=(const Result&) = delete;
};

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

// Every secret the URL carries, raw and decoded: the whole user information (a user name may be
// a password typed in the wrong place), its part after the first ':' (the password), the form
// libpq reads (UrlForLibpq), and password=... parameters.
std::vector<std::string> UrlSecrets(const std::string& url) {
  std::vector<std::string> out;
  const UserInfo u = FindUserInfo(url);
  if (u.Present()) {
    const std::string info = url.substr(u.begin, u.at - u.begin);
    out.push_back(info);
    const std::string libpq = UrlForLibpq(url);
    out.push_back(libpq.substr(u.begin, libpq.find('@', u.begin) - u.begin));
    const size_t colon = info.find(':');
    if (colon != std::string::npos) out.push_back(info.substr(colon + 1));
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
  // The longest first: a secret that contains another is replaced whole.
  std::sort(out.begin(), out.end(),
            [](const std::string& a, const std::string& b) { return a.size() > b.size(); });
  return out;
}

using Clock = std::chrono::steady_clock;

// Issue 32: how long a station tries to connect again after its connection was lost (the server
// stopped or restarted) before the loss ends the command (Reconnecting).
constexpr double kReconnectBudgetS = 30;

Param ParamOf(const ColumnValue& v);

// A limit on a wait for the server.
struct Limit {
  Clock::time_point started;  // when the wait began
  Clock::time_point at;
  int seconds = 0;          // 0: none
  const char* name = "";    // the setting that gave it: "connect_timeout", "statement_timeout"
};

Limit LimitOf(int seconds, const char* name) {
  const Clock::time_point now = Clock::now();
  return {now, now + std::chrono::seconds(seconds), seconds, name};
}

class PostgresStore : public Store {
 public:
  PostgresStore(const std::string& url, const HistoryOptions& options);
  ~PostgresStore() override { Pq().PQfinish(conn_); }
  long long Record(const HistoryRecord& record) override;
  std::optional<HistoryRecord> Find(const HistoryKey& key) override;
  std::optional<HistoryRecord> LatestInFolder(const std::string& output_dir) override;
  size_t Count() override;
  std::vector<HistoryRecord> All() override;
  std::vector<std::pair<long long, StoredRow>> StoredRows() override;
  long long RecordDisposition(const Disposition& d) override;
  std::vector<Disposition> Dispositions() override;
  // history init: the roles' grants on the tables (the roles made if missing); their names.
  std::vector<std::string> Grant(const HistoryRoles& roles);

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
    throw IoError(Str(masked_, ": ", what, ": ",
                      conn_ ? Scrub(Pq().PQerrorMessage(conn_)) : std::string("no connection")));
  }
  // The server as messages name it: "127.0.0.1:5432", or the socket folder and port.
  std::string Server() const {
    const char* host = conn_ ? Pq().PQhost(conn_) : nullptr;
    const char* port = conn_ ? Pq().PQport(conn_) : nullptr;
    const std::string h = host && *host ? host : "localhost";
    const std::string p = port && *port ? port : "5432";
    return h[0] == '/' ? Str("on the socket in ", h, " port ", p) : Str(h, ":", p);
  }
  // Ends the connection (nothing more is sent or awaited on it) and throws IoError.
  [[noreturn]] void GiveUp(const std::string& what, const std::string& why) {
    const std::string server = Server();
    Pq().PQfinish(conn_);
    conn_ = nullptr;
    throw IoError(Str(masked_, ": ", what, ": ", why, " from the server ", Scrub(server)));
  }
  // Waits at most 0.2 s for the socket to be ready for `events`; true when it is. Gives up once
  // `limit` has passed, or stop_grace_s after the stop flag became true or this wait began,
  // whichever is later (a lens finished after the stop still gets its row recorded).
  bool AwaitSocket(short events, const Limit& limit, const std::string& what) {
    const Clock::time_point now = Clock::now();
    if (limit.seconds > 0 && now >= limit.at)
      GiveUp(what, Str("no answer within ", limit.seconds, " s (", limit.name, ")"));
    if (options_.stop && options_.stop->load()) {
      if (!stop_seen_) stop_seen_ = now;
      const Clock::time_point since = std::max(*stop_seen_, limit.started);
      if (std::chrono::duration<double>(now - since).count() >= options_.stop_grace_s)
        GiveUp(what, "stopped (SIGTERM or Ctrl-C) while waiting for an answer");
    }
    struct pollfd p{Pq().PQsocket(conn_), events, 0};
    if (p.fd < 0) Fail(what);
    return ::poll(&p, 1, 200) > 0;
  }
  // Sends `sql` (with text parameters, or without: then it may hold several statements) and
  // waits for every result within the statement timeout; `out` gets the first that failed, or
  // the last. Throws IoError unless its status is `expect`.
  void Run(Result& out, const std::string& sql, const std::vector<Param>* params,
           ExecStatusType expect, const std::string& what) {
    if (!conn_) throw IoError(Str(masked_, ": ", what, ": the connection was given up before"));
    std::vector<std::string> texts;
    std::vector<const char*> values;
    if (params) {
      texts.reserve(params->size());
      for (const Param& p : *params) {
        texts.push_back(p ? StorableText(*p) : std::string());
        values.push_back(p ? texts.back().c_str() : nullptr);
      }
    }
    const int sent =
        params ? Pq().PQsendQueryParams(conn_, sql.c_str(), static_cast<int>(values.size()),
                                        nullptr, values.data(), nullptr, nullptr, 0)
               : Pq().PQsendQuery(conn_, sql.c_str());
    if (!sent) Fail(what);
    const Limit limit = LimitOf(options_.statement_timeout_s, "statement_timeout");
    for (;;) {
      while (!Pq().PQisBusy(conn_)) {
        PGresult* r = Pq().PQgetResult(conn_);
        if (!r) {
          if (Pq().PQresultStatus(out.r) != expect) Fail(what);
          return;
        }
        if (out.r && Pq().PQresultStatus(out.r) == PGRES_FATAL_ERROR) {
          Pq().PQclear(r);
        } else {
          Pq().PQclear(out.r);
          out.r = r;
        }
      }
      AwaitSocket(POLLIN, limit, what);
      if (!Pq().PQconsumeInput(conn_)) Fail(what);
    }
  }
  void Exec(Result& out, const std::string& sql, const std::vector<Param>& params,
            ExecStatusType expect, const std::string& what) {
    Run(out, sql, &params, expect, what);
  }
  // A parameterless command (it may hold several statements, as the schema does).
  void Command(const std::string& sql, const std::string& what) {
    Result r;
    Run(r, sql, nullptr, PGRES_COMMAND_OK, what);
  }
  // After a failure inside a transaction: ROLLBACK where the connection still answers.
  void Rollback() {
    if (!conn_ || Pq().PQstatus(conn_) != CONNECTION_OK) return;
    try {
      Command("ROLLBACK", "cannot roll back");
    } catch (const IoError&) {
    }
  }
  void Open(const std::string& url);  // connects, sets the session up, checks the schema
  void Connect(const std::string& url);
  // A row read by column name (PQfnumber), not by position; valid while `r` is.
  static ColumnReader Reader(const PGresult* r, int row) {
    auto index = [r](const std::string& name) {
      const int i = Pq().PQfnumber(r, Str("\"", name, "\"").c_str());
      if (i < 0) throw IoError(Str("history: the query has no column '", name, "'"));
      return i;
    };
    ColumnReader in;
    in.text = [r, row, index](const std::string& name) {
      return std::string(Pq().PQgetvalue(r, row, index(name)));
    };
    in.real = [r, row, index](const std::string& name) {
      const int i = index(name);
      return Pq().PQgetisnull(r, row, i) ? kUnset
                                         : std::strtod(Pq().PQgetvalue(r, row, i), nullptr);
    };
    in.integer = [r, row, index](const std::string& name) {
      const int i = index(name);
      return Pq().PQgetisnull(r, row, i) ? 0LL
                                         : std::strtoll(Pq().PQgetvalue(r, row, i), nullptr, 10);
    };
    return in;
  }
  static HistoryRecord Row(const PGresult* r, int row) { return RecordFromColumns(Reader(r, row)); }
  void ChainExistingRows();
  std::optional<HistoryRecord> Latest(const std::string& where, const std::vector<Param>& params) {
    return Reconnecting([&](bool) -> std::optional<HistoryRecord> {
      Result r;
      Exec(r, Str("SELECT ", SelectedColumns(), " FROM checks WHERE ", where,
                  " ORDER BY id DESC LIMIT 1"),
           params, PGRES_TUPLES_OK, "cannot query the history");
      if (Pq().PQntuples(r.r) == 0) return std::nullopt;
      return Row(r.r, 0);
    });
  }
  // Issue 32: an operation whose connection was lost (the server stopped or restarted, the
  // connection reset) runs again on a new connection, tried after 0.5, 1, 2, 4, 8, 8, ... s
  // until kReconnectBudgetS have passed since the loss (or at the stop flag): then the loss is
  // thrown, as without the retry. `attempt(again)` runs the operation; `again` is true on a new
  // connection (Record looks there for the row whose commit may have arrived). Not for a wait
  // given up (connect_timeout, statement_timeout, the stop): that connection is not lost.
  template <class F>
  auto Reconnecting(F&& attempt) -> decltype(attempt(false)) {
    std::optional<Clock::time_point> lost;
    double pause_s = 0.5;
    for (bool again = false;; again = true) {
      try {
        return attempt(again);
      } catch (const IoError& e) {
        if (!conn_ || Pq().PQstatus(conn_) != CONNECTION_BAD) throw;
        if (!lost) lost = Clock::now();
        Reconnect(*lost, pause_s, e.what());
      }
    }
  }
  // Connects again after a loss at `lost` (pauses doubling from `pause_s`, at most 8 s), or
  // throws IoError with `error` once the budget is spent or the stop flag is set.
  void Reconnect(Clock::time_point lost, double& pause_s, const std::string& error) {
    LogWarning(error, " (connecting again for up to ", kReconnectBudgetS, " s)");
    for (;;) {
      const double spent = std::chrono::duration<double>(Clock::now() - lost).count();
      if (spent + pause_s > kReconnectBudgetS)
        throw IoError(Str(error, " (no connection again within ", kReconnectBudgetS, " s)"));
      const Clock::time_point until =
          Clock::now() + std::chrono::milliseconds(static_cast<long long>(pause_s * 1000));
      while (Clock::now() < until) {
        if (options_.stop && options_.stop->load())
          throw IoError(Str(error, " (stopped while connecting again)"));
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
      pause_s = std::min(2 * pause_s, 8.0);
      Pq().PQfinish(conn_);
      conn_ = nullptr;
      try {
        Open(url_);
        LogWarning(masked_, ": connected again");
        return;
      } catch (const IoError& e) {
        LogDebug(e.what());
      }
    }
  }
  // After a lost connection, under the chain's lock (so a transaction of the lost connection has
  // ended): the id of the row with exactly `row`'s content (its chain fields aside) when the lost
  // commit had arrived; none when it had not.
  std::optional<long long> RecordedBefore(const StoredRow& row, const std::string& what) {
    Result r;
    Exec(r, Str("SELECT ", SelectedColumns(), " FROM checks WHERE lens_id = $1 AND ",
                "started_utc = $2 AND finished_utc = $3 ORDER BY id"),
         {ParamOf(row[ColumnIndex("lens_id")]), ParamOf(row[ColumnIndex("started_utc")]),
          ParamOf(row[ColumnIndex("finished_utc")])},
         PGRES_TUPLES_OK, what);
    const std::set<size_t> chain = {ColumnIndex("chain_schema"), ColumnIndex("prev_sha256"),
                                    ColumnIndex("row_sha256")};
    auto same = [](const ColumnValue& a, const ColumnValue& b) {
      const auto* x = std::get_if<double>(&a);
      const auto* y = std::get_if<double>(&b);
      return a == b || (x && y && std::isnan(*x) && std::isnan(*y));
    };
    for (int i = 0; i < Pq().PQntuples(r.r); ++i) {
      const ColumnReader in = Reader(r.r, i);
      const StoredRow there = StoredRowOf(in);
      bool equal = there.size() == row.size();
      for (size_t c = 0; equal && c < row.size(); ++c) equal = chain.count(c) || same(there[c], row[c]);
      if (equal) return in.integer("id");
    }
    return std::nullopt;
  }
  int SchemaVersion();
  void Setup();

  std::string url_;  // as given (for a new connection after a lost one)
  std::string masked_;
  HistoryOptions options_;
  std::vector<std::string> secrets_;
  PGconn* conn_ = nullptr;  // null once given up
  std::optional<Clock::time_point> stop_seen_;  // when the stop flag was first seen
};

PostgresStore::PostgresStore(const std::string& url, const HistoryOptions& options)
    : url_(url), masked_(MaskedLocation(url)), options_(options) {
  secrets_ = UrlSecrets(url);
  if (const char* env = std::getenv("PGPASSWORD")) secrets_.push_back(env);
  try {
    Open(url);
  } catch (...) {
    Pq().PQfinish(conn_);  // no destructor runs for a constructor that throws
    conn_ = nullptr;
    throw;
  }
}

void PostgresStore::Open(const std::string& url) {
  Connect(url);
  // The password libpq used, wherever it came from (URL, PGPASSWORD, PGPASSFILE, ~/.pgpass).
  if (const char* used = Pq().PQpass(conn_)) secrets_.push_back(used);
  // Notices ("relation already exists, skipping") go to the debug log, not to stderr.
  Pq().PQsetNoticeProcessor(
      conn_,
      [](void* self, const char* message) {
        LogDebug(static_cast<const PostgresStore*>(self)->masked_, ": ",
                 static_cast<const PostgresStore*>(self)->Scrub(message));
      },
      this);
  // The server ends a statement that runs too long itself; the client's wait covers a server
  // that does not answer at all.
  Command(Str("SET statement_timeout = ", std::max(0, options_.statement_timeout_s) * 1000,
              options_.read_only ? "; SET default_transaction_read_only = on" : ""),
          "cannot set the statement timeout");
  const int version = SchemaVersion();
  if (version == kSchemaVersion) return;
  if (options_.read_only)
    throw IoError(Str(masked_, ": no lensqc history there (no table lensqc_schema)"));
  Setup();
}

// Connects without blocking: the wait is bounded by connect_timeout and ends at the stop flag.
void PostgresStore::Connect(const std::string& url) {
  const std::string libpq_url = UrlForLibpq(url);
  const std::string timeout = std::to_string(options_.connect_timeout_s);
  // Earlier keywords yield to the URL's own parameters; PGCONNECT_TIMEOUT to none but the URL.
  std::vector<const char*> keys, values;
  if (!std::getenv("PGCONNECT_TIMEOUT")) keys.push_back("connect_timeout"), values.push_back(timeout.c_str());
  // UTF-8 as a connection setting: PQsetClientEncoding would wait for the server unbounded.
  keys.push_back("client_encoding"), values.push_back("UTF8");
  keys.push_back("dbname"), values.push_back(libpq_url.c_str());
  keys.push_back(nullptr), values.push_back(nullptr);
  conn_ = Pq().PQconnectStartParams(keys.data(), values.data(), 1);
  if (!conn_) throw IoError(masked_ + ": cannot connect: out of memory");
  const std::string what = "cannot connect to the history database";
  if (Pq().PQstatus(conn_) == CONNECTION_BAD) Fail(what);
  int seconds = 0;  // libpq's connect_timeout as it took it (the URL's, the environment's, ours)
  if (PQconninfoOption* info = Pq().PQconninfo(conn_)) {
    for (const PQconninfoOption* o = info; o->keyword; ++o)
      if (std::strcmp(o->keyword, "connect_timeout") == 0 && o->val) seconds = std::atoi(o->val);
    Pq().PQconninfoFree(info);
  }
  if (seconds == 1) seconds = 2;  // libpq's own rule: 1 s is too short to mean it
  const Limit limit = LimitOf(std::max(0, seconds), "connect_timeout");
  for (PostgresPollingStatusType st = PGRES_POLLING_WRITING; st != PGRES_POLLING_OK;) {
    if (st == PGRES_POLLING_FAILED) {
      if (const char* used = Pq().PQpass(conn_)) secrets_.push_back(used);  // from any source
      Fail(what);
    }
    while (!AwaitSocket(st == PGRES_POLLING_READING ? POLLIN : POLLOUT, limit, what)) {
    }
    st = Pq().PQconnectPoll(conn_);
  }
}

// 0 for a database without the history's tables. Reads only: a station whose user may not
// create tables opens a database that is already set up.
int PostgresStore::SchemaVersion() {
  {
    // A query naming a missing table fails as it is parsed: ask for the table first.
    Result exists;
    Exec(exists, "SELECT to_regclass('lensqc_schema') IS NOT NULL", {}, PGRES_TUPLES_OK,
         "cannot read the history's schema version");
    if (std::string(Pq().PQgetvalue(exists.r, 0, 0)) != "t") return 0;
  }
  Result r;
  Exec(r, "SELECT COALESCE(MAX(version), 0) FROM lensqc_schema", {}, PGRES_TUPLES_OK,
       "cannot read the history's schema version");
  const int v = std::atoi(Pq().PQgetvalue(r.r, 0, 0));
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
    Command(TableSql(), "cannot create the history tables (the user needs CREATE on the schema)");
    Result version;
    Exec(version, "SELECT COALESCE(MAX(version), 0) FROM lensqc_schema", {}, PGRES_TUPLES_OK,
         "cannot read the history's schema version");
    const int stored = std::atoi(Pq().PQgetvalue(version.r, 0, 0));
    // An older schema lacks only columns (as SQLite's from version 2): each added with its
    // default, every row kept; then the new version is recorded.
    const std::string added = stored > 0 ? AddedColumnsSql(stored, Backend::kPostgres) : "";
    if (!added.empty())
      Command(added, "cannot migrate the history table (the user needs to own it)");
    if (stored > 0 && stored < 6) ChainExistingRows();  // the chain starts at this migration
    if (stored < kSchemaVersion) {
      Result insert;
      Exec(insert, "INSERT INTO lensqc_schema (version) VALUES ($1)",
           {std::to_string(kSchemaVersion)}, PGRES_COMMAND_OK, "cannot set the schema version");
    }
    Command("COMMIT", "cannot commit the history tables");
  } catch (...) {
    Rollback();
    throw;
  }
}

// A stored value as a text parameter (NULL for a real that is not finite).
Param ParamOf(const ColumnValue& v) {
  if (const auto* t = std::get_if<std::string>(&v)) return *t;
  if (const auto* d = std::get_if<double>(&v))
    return std::isfinite(*d) ? Param(ExactNumber(*d)) : std::nullopt;
  return std::to_string(std::get<long long>(v));
}

long long PostgresStore::Record(const HistoryRecord& record) {
  const std::vector<Column>& columns = HistoryColumns();
  std::string names = "id", placeholders = "$1";
  for (size_t i = 0; i < columns.size(); ++i) {
    names += ", " + columns[i].name;
    placeholders += Str(", $", i + 2);
  }
  const std::string what = Str("cannot record lens '", record.key.lens_id, "'");
  // Its own transaction: the row is there whole or not at all. The chain's lock (an advisory
  // lock, which needs no right on the table) makes the writers one at a time from reading the
  // latest row to the commit, so ids and the chain keep one order. After a lost connection
  // (Reconnecting) the row is looked for first: its commit may have arrived (never a second row).
  return Reconnecting([&](bool again) {
    StoredRow row = StoredRowOf(record);
    Command("BEGIN", what);
    try {
      Result lock, head, next, r;
      Exec(lock, "SELECT pg_advisory_xact_lock($1)", {std::to_string(kChainLock)},
           PGRES_TUPLES_OK, what);
      if (const std::optional<long long> had = again ? RecordedBefore(row, what) : std::nullopt) {
        Command("COMMIT", what);
        return *had;
      }
      Exec(head, "SELECT row_sha256 FROM checks ORDER BY id DESC LIMIT 1", {}, PGRES_TUPLES_OK,
           what);
      Exec(next, "SELECT nextval(pg_get_serial_sequence('checks', 'id'))", {}, PGRES_TUPLES_OK,
           what);
      const long long id = std::strtoll(Pq().PQgetvalue(next.r, 0, 0), nullptr, 10);
      ChainRow(id, Pq().PQntuples(head.r) ? Pq().PQgetvalue(head.r, 0, 0) : "", row);
      std::vector<Param> params = {std::to_string(id)};
      for (const ColumnValue& v : row) params.push_back(ParamOf(v));
      Exec(r, Str("INSERT INTO checks (", names, ") VALUES (", placeholders, ")"), params,
           PGRES_COMMAND_OK, what);
      Command("COMMIT", what);
      return id;
    } catch (...) {
      Rollback();
      throw;
    }
  });
}

std::vector<std::pair<long long, StoredRow>> PostgresStore::StoredRows() {
  Result r;
  Exec(r, Str("SELECT ", SelectedColumns(), " FROM checks ORDER BY id"), {}, PGRES_TUPLES_OK,
       "cannot read the history");
  std::vector<std::pair<long long, StoredRow>> rows;
  for (int i = 0; i < Pq().PQntuples(r.r); ++i) {
    const ColumnReader in = Reader(r.r, i);
    rows.emplace_back(in.integer("id"), StoredRowOf(in));
  }
  return rows;
}

long long PostgresStore::RecordDisposition(const Disposition& d) {
  const std::string what = Str("cannot record the disposition of lens '", d.lens_id, "'");
  Command("BEGIN", what);  // under the chain's lock, as Record
  try {
    Result lock, check, head, next, r;
    Exec(lock, "SELECT pg_advisory_xact_lock($1)", {std::to_string(kChainLock)}, PGRES_TUPLES_OK,
         what);
    Exec(check, "SELECT row_sha256 FROM checks WHERE id = $1", {std::to_string(d.check_id)},
         PGRES_TUPLES_OK, what);
    if (Pq().PQntuples(check.r) == 0 || d.check_sha256 != Pq().PQgetvalue(check.r, 0, 0))
      throw InvalidInputError(Str(masked_, ": no row ", d.check_id, " with hash ", d.check_sha256,
                                  " to decide on"));
    Exec(head, "SELECT row_sha256 FROM dispositions ORDER BY id DESC LIMIT 1", {},
         PGRES_TUPLES_OK, what);
    Exec(next, "SELECT nextval(pg_get_serial_sequence('dispositions', 'id'))", {},
         PGRES_TUPLES_OK, what);
    Disposition x = d;
    ChainDisposition(std::strtoll(Pq().PQgetvalue(next.r, 0, 0), nullptr, 10),
                     Pq().PQntuples(head.r) ? Pq().PQgetvalue(head.r, 0, 0) : "", x);
    std::vector<Param> params = {std::to_string(x.row_id)};
    std::string placeholders = "$1";
    for (const ColumnValue& v : DispositionValues(x)) {
      params.push_back(ParamOf(v));
      placeholders += Str(", $", params.size());
    }
    Exec(r, Str("INSERT INTO dispositions (id, ", kDispositionColumns, ") VALUES (", placeholders,
                ")"),
         params, PGRES_COMMAND_OK, what);
    Command("COMMIT", what);
    return x.row_id;
  } catch (...) {
    Rollback();
    throw;
  }
}

std::vector<Disposition> PostgresStore::Dispositions() {
  Result r;
  Exec(r, Str("SELECT id, ", kDispositionColumns, " FROM dispositions ORDER BY id"), {},
       PGRES_TUPLES_OK, "cannot read the dispositions");
  std::vector<Disposition> out;
  for (int i = 0; i < Pq().PQntuples(r.r); ++i)
    out.push_back(DispositionFromColumns(Reader(r.r, i)));
  return out;
}

// Migration to schema 6 (inside Setup's transaction): the rows there chained in id order.
void PostgresStore::ChainExistingRows() {
  std::string prev;
  for (auto& [id, row] : StoredRows()) {
    ChainRow(id, prev, row);
    prev = std::get<std::string>(row[ColumnIndex("row_sha256")]);
    Result u;
    Exec(u, "UPDATE checks SET chain_schema = $1, prev_sha256 = $2, row_sha256 = $3 WHERE id = $4",
         {ParamOf(row[ColumnIndex("chain_schema")]), ParamOf(row[ColumnIndex("prev_sha256")]),
          prev, std::to_string(id)},
         PGRES_COMMAND_OK, "cannot chain the history's rows (the user needs to own the table)");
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
  return Reconnecting([&](bool) {
    Result r;
    Exec(r, "SELECT COUNT(*) FROM checks", {}, PGRES_TUPLES_OK, "cannot count the history");
    return static_cast<size_t>(std::strtoull(Pq().PQgetvalue(r.r, 0, 0), nullptr, 10));
  });
}

std::vector<HistoryRecord> PostgresStore::All() {
  Result r;
  Exec(r, Str("SELECT ", SelectedColumns(), " FROM checks ORDER BY id"), {}, PGRES_TUPLES_OK,
       "cannot read the history");
  std::vector<HistoryRecord> rows;
  for (int i = 0; i < Pq().PQntuples(r.r); ++i) rows.push_back(Row(r.r, i));
  return rows;
}

// `name` as a quoted SQL identifier, refused unless a plain lower-case one.
std::string RoleIdentifier(const std::string& name, const char* which) {
  bool ok = !name.empty() && name.size() <= 63 && (std::islower(static_cast<unsigned char>(name[0])) || name[0] == '_');
  for (char c : name) ok = ok && (std::islower(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)) || c == '_');
  if (!ok)
    throw InvalidInputError(Str("--", which, "-role '", PrintableText(name), "': not a role name "
                                "(lower-case letters, digits and '_', at most 63)"));
  return Str("\"", name, "\"");
}

std::vector<std::string> PostgresStore::Grant(const HistoryRoles& roles) {
  const std::string station = RoleIdentifier(roles.station, "station");
  const std::string reader = RoleIdentifier(roles.reader, "reader");
  const std::string what = "cannot grant the roles their rights";
  std::vector<std::string> created;
  Command("BEGIN", what);
  try {
    for (const std::string* role : {&roles.station, &roles.reader}) {
      Result exists;
      Exec(exists, "SELECT 1 FROM pg_roles WHERE rolname = $1", {*role}, PGRES_TUPLES_OK, what);
      if (Pq().PQntuples(exists.r) > 0) continue;
      Command(Str("CREATE ROLE \"", *role, "\" NOLOGIN"),
              Str("cannot create the role '", *role, "' (the user needs CREATEROLE, or create it first)"));
      created.push_back(*role);
    }
    Result schema;
    Exec(schema, "SELECT quote_ident(current_schema())", {}, PGRES_TUPLES_OK, what);
    const std::string tables = "checks, dispositions, lensqc_schema";
    const std::string sequences = "checks_id_seq, dispositions_id_seq";
    // Whatever they had before goes: the rights below are all they have on the history.
    Command(Str("REVOKE ALL ON ", tables, " FROM ", station, ", ", reader, ";\n",
                "REVOKE ALL ON SEQUENCE ", sequences, " FROM ", station, ", ", reader, ";\n",
                "GRANT USAGE ON SCHEMA ", Pq().PQgetvalue(schema.r, 0, 0), " TO ", station, ", ",
                reader, ";\n",
                "GRANT SELECT, INSERT ON checks, dispositions TO ", station, ";\n",
                "GRANT SELECT ON lensqc_schema TO ", station, ";\n",
                "GRANT USAGE ON SEQUENCE ", sequences, " TO ", station, ";\n",
                "GRANT SELECT ON ", tables, " TO ", reader, ";\n"),
            Str(what, " (the user needs to own the history's tables)"));
    Command("COMMIT", what);
  } catch (...) {
    Rollback();
    throw;
  }
  return created;
}

}  // namespace

InitResult InitPostgres(const std::string& url, const HistoryRoles& roles,
                        const HistoryOptions& options) {
  PostgresStore store(url, options);
  InitResult r;
  r.postgres = true;
  r.roles_created = store.Grant(roles);
  r.rows = store.Count();
  return r;
}

std::unique_ptr<Store> OpenPostgres(const std::string& url, const HistoryOptions& options) {
  return std::make_unique<PostgresStore>(url, options);
}

}  // namespace lensqc::qc::history_internal
