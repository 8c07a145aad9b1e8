// The history's plant-side promises (issues 27.4b, 27.6, 27.7): a PostgreSQL server that accepts
// and never answers ends a connection or a statement within its timeout, or within the stop
// grace after a stop; a URL's user information ends at its last '@' and is never shown; a
// reader opens an SQLite history read-only (no write, no -wal or -shm left, an older schema
// refused with the migrate command named), and MigrateHistory migrates it.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sqlite3.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>

#include "core/errors.h"
#include "core/log.h"
#include "qc/plant/history.h"
#include "qc/plant/history_backend.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

namespace fs = std::filesystem;
using SteadyClock = std::chrono::steady_clock;

// A PostgreSQL server on 127.0.0.1 that never answers: `silent` accepts and reads nothing;
// otherwise it answers the start-up (no SSL, no password) and then never a query. Ends with
// the test.
class MuteServer {
 public:
  explicit MuteServer(bool silent) : silent_(silent) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t n = sizeof a;
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&a), n) != 0 || ::listen(fd_, 8) != 0 ||
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &n) != 0)
      throw std::runtime_error("cannot listen on 127.0.0.1");
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this] { Serve(); });
  }
  ~MuteServer() {
    ::shutdown(fd_, SHUT_RDWR);
    thread_.join();
    for (int c : clients_) ::close(c);
    ::close(fd_);
  }
  int port() const { return port_; }

 private:
  void Serve() {
    for (;;) {
      const int c = ::accept(fd_, nullptr, nullptr);
      if (c < 0) return;
      clients_.push_back(c);
      if (silent_) continue;
      for (;;) {  // SSLRequest: 'N'; the start-up message: AuthenticationOk, ReadyForQuery
        unsigned char head[8];
        if (::recv(c, head, 8, MSG_WAITALL) != 8) break;
        uint32_t length = 0, code = 0;
        std::memcpy(&length, head, 4);
        std::memcpy(&code, head + 4, 4);
        length = ntohl(length), code = ntohl(code);
        if (length < 8 || length > 10000) break;
        std::string rest(length - 8, '\0');
        if (length > 8 && ::recv(c, rest.data(), rest.size(), MSG_WAITALL) < 0) break;
        if (code == 80877103) {
          if (::send(c, "N", 1, 0) != 1) break;
          continue;
        }
        const unsigned char ok[] = {'R', 0, 0, 0, 8, 0, 0, 0, 0, 'Z', 0, 0, 0, 5, 'I'};
        if (::send(c, ok, sizeof ok, 0) != static_cast<ssize_t>(sizeof ok)) break;
        break;  // the queries that follow are read by nobody
      }
    }
  }
  bool silent_;
  int fd_ = -1, port_ = 0;
  std::vector<int> clients_;
  std::thread thread_;
};

// The message of opening `url`, and the seconds it took.
std::pair<std::string, double> OpenError(const std::string& url, const HistoryOptions& o) {
  const auto start = SteadyClock::now();
  std::string message = "no error";
  try {
    History h(url, o);
  } catch (const IoError& e) {
    message = e.what();
  }
  return {message, std::chrono::duration<double>(SteadyClock::now() - start).count()};
}

TEST(HistoryServer, AServerThatAcceptsAndNeverAnswersEndsTheConnectionAtItsTimeout) {
  MuteServer server(true);
  HistoryOptions o;
  o.connect_timeout_s = 2;
  const std::string url = Str("postgresql://qc:pw@127.0.0.1:", server.port(), "/lab");
  const auto [m, seconds] = OpenError(url, o);
  EXPECT_NE(m.find("no answer within 2 s (connect_timeout)"), std::string::npos) << m;
  EXPECT_NE(m.find(Str("127.0.0.1:", server.port())), std::string::npos) << m;  // the server
  EXPECT_GE(seconds, 1.9);
  EXPECT_LT(seconds, 5.0);
  // The URL's own connect_timeout wins over the option.
  const auto [m2, s2] = OpenError(url + "?connect_timeout=3", o);
  EXPECT_NE(m2.find("within 3 s"), std::string::npos) << m2;
  EXPECT_GE(s2, 2.9);
}

TEST(HistoryServer, AStatementWithoutAnAnswerEndsAtTheStatementTimeout) {
  MuteServer server(false);
  HistoryOptions o;
  o.statement_timeout_s = 2;
  const auto [m, seconds] =
      OpenError(Str("postgresql://qc@127.0.0.1:", server.port(), "/lab?sslmode=disable"), o);
  EXPECT_NE(m.find("no answer within 2 s (statement_timeout) from the server 127.0.0.1:"),
            std::string::npos)
      << m;
  EXPECT_GE(seconds, 1.9);
  EXPECT_LT(seconds, 5.0);
}

TEST(HistoryServer, AStopEndsAnyWaitWithinTheGrace) {
  for (const bool silent : {true, false}) {
    MuteServer server(silent);
    std::atomic<bool> stop{false};
    HistoryOptions o;  // the default timeouts: 10 s and 60 s
    o.stop = &stop;
    o.stop_grace_s = 1;
    std::thread stopper([&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
      stop = true;
    });
    const auto [m, seconds] =
        OpenError(Str("postgresql://qc@127.0.0.1:", server.port(), "/lab?sslmode=disable"), o);
    stopper.join();
    EXPECT_NE(m.find("stopped (SIGTERM or Ctrl-C)"), std::string::npos) << m;
    EXPECT_LT(seconds, 3.0) << silent;
  }
  // A wait that begins after the stop still gets its grace (a lens finished after the stop is
  // recorded): a stop set before opening ends the connection's wait stop_grace_s later.
  MuteServer server(true);
  std::atomic<bool> stop{true};
  HistoryOptions o;
  o.stop = &stop;
  o.stop_grace_s = 1;
  const auto [m, seconds] = OpenError(Str("postgresql://qc@127.0.0.1:", server.port(), "/lab"), o);
  EXPECT_NE(m.find("stopped (SIGTERM or Ctrl-C)"), std::string::npos) << m;
  EXPECT_GE(seconds, 0.9);
}

TEST(HistoryUrl, TheUserInformationEndsAtItsLastAtSignAndIsNeverShown) {
  using history_internal::FindUserInfo;
  using history_internal::UrlForLibpq;
  const std::string url = "postgresql://user:SEC@RETPW@127.0.0.1:1/db";
  EXPECT_EQ(FindUserInfo(url).at, url.find("@127"));
  EXPECT_EQ(UrlForLibpq(url), "postgresql://user:SEC%40RETPW@127.0.0.1:1/db");
  EXPECT_EQ(UrlForLibpq("postgresql://db.lab/lensqc?x=a@b"), "postgresql://db.lab/lensqc?x=a@b");
  EXPECT_EQ(MaskedLocation(url), "postgresql://***@127.0.0.1:1/db");
  EXPECT_EQ(MaskedLocation("postgresql://user@pass@db/lab"), "postgresql://***@db/lab");
  EXPECT_EQ(MaskedLocation("postgresql://db/lab@x"), "postgresql://db/lab@x");
  // libpq is given the password whole: the host it fails on is the real one, and no part of
  // the user information is in the message.
  HistoryOptions o;
  o.connect_timeout_s = 2;
  const auto [m, seconds] = OpenError(url, o);
  for (const char* part : {"SEC", "RETPW", "user"}) EXPECT_EQ(m.find(part), std::string::npos) << m;
  EXPECT_NE(m.find("127.0.0.1"), std::string::npos) << m;
  EXPECT_EQ(m.find("could not translate host name"), std::string::npos) << m;
}

// An SQLite file made as a version 3 history (no who-and-where columns), in WAL mode.
void MakeVersion3(const fs::path& path) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  const char* sql =
      "PRAGMA journal_mode=WAL; CREATE TABLE checks (id INTEGER PRIMARY KEY, lens_id TEXT NOT "
      "NULL, started_utc TEXT NOT NULL, finished_utc TEXT NOT NULL, design_path TEXT NOT NULL, "
      "design_sha256 TEXT NOT NULL, measured_path TEXT NOT NULL, measured_sha256 TEXT NOT NULL, "
      "options_json TEXT NOT NULL, options_sha256 TEXT NOT NULL, verdict TEXT NOT NULL, reason "
      "TEXT NOT NULL, rms_um REAL, pv_um REAL, min_um REAL, max_um REAL, mean_sphere_p95_dpt "
      "REAL, cylinder_p95_dpt REAL, points_read INTEGER NOT NULL, points_used INTEGER NOT NULL, "
      "outliers INTEGER NOT NULL, check_seconds REAL NOT NULL, output_dir TEXT NOT NULL, "
      "lensqc_version TEXT NOT NULL DEFAULT '', figures_json TEXT NOT NULL DEFAULT '{}');"
      "INSERT INTO checks VALUES (1, 'L1', '2026-12-14T09:00:00Z', '2026-12-14T09:00:01Z', "
      "'/d.step', 'dd', '/m.xyz', 'mm', '{}', 'oo', 'pass', 'ok', 0.3, 2, -1, 1, 0.05, 0.1, 9, "
      "9, 0, 0.5, '/out/L1', '0.0.9', '{}'); PRAGMA user_version=3;";
  ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
}

std::string Bytes(const fs::path& p) {
  std::stringstream s;
  s << std::ifstream(p, std::ios::binary).rdbuf();
  return s.str();
}

TEST(HistoryReader, OpensReadOnlyRefusesAnOlderSchemaAndLeavesNoFilesBeside) {
  const fs::path dir = testing::ScratchDir();
  const fs::path db = dir / "h.sqlite";
  MakeVersion3(db);
  ASSERT_FALSE(fs::exists(dir / "h.sqlite-wal"));
  const std::string before = Bytes(db);
  HistoryOptions reader;
  reader.read_only = true;
  try {
    History h(db, reader);
    ADD_FAILURE() << "an older schema was opened";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("'lensqc history migrate --db " + db.string() + "'"),
              std::string::npos)
        << e.what();
  }
  EXPECT_EQ(Bytes(db), before);  // not migrated
  for (const char* beside : {"h.sqlite-wal", "h.sqlite-shm", "h.sqlite-journal"})
    EXPECT_FALSE(fs::exists(dir / beside)) << beside;
  // Migrated by the explicit command, every row kept; then read read-only, nothing beside.
  const MigrationResult m = MigrateHistory(db);
  EXPECT_EQ(m.from_version, 3);
  EXPECT_EQ(m.to_version, history_internal::kSchemaVersion);
  EXPECT_EQ(m.rows, 1u);
  const std::string migrated = Bytes(db);
  {
    const History h(db, reader);
    ASSERT_EQ(h.All().size(), 1u);
    EXPECT_EQ(h.All()[0].key.lens_id, "L1");
  }
  EXPECT_EQ(Bytes(db), migrated);
  for (const char* beside : {"h.sqlite-wal", "h.sqlite-shm"})
    EXPECT_FALSE(fs::exists(dir / beside)) << beside;
  // A second migration has nothing to do.
  EXPECT_EQ(MigrateHistory(db).from_version, history_internal::kSchemaVersion);
  // Issue 32: the row it had is chained at the migration, and the rows after it follow it.
  {
    History h(db);
    EXPECT_EQ(h.All()[0].chain_schema, history_internal::kSchemaVersion);
    HistoryRecord next = h.All()[0];
    next.key.lens_id = "L2";
    h.Record(next);
    const ChainVerification v = h.VerifyChain();
    EXPECT_TRUE(v.intact) << v.problem;
    EXPECT_EQ(v.rows, 2u);
  }
}

// Issue 32: stations opening one new SQLite history at the same moment. Converting a new file to
// WAL needs it to itself and SQLite runs no busy handler for it: 6 processes at once, 30 times,
// made about 3 % of them stop at once with "database is locked" before the fix. Each process here
// opens the history and records a row; every one must succeed, every row be there, the chain hold.
TEST(HistorySqlite, ProcessesOpeningANewHistoryAtOnceWaitForEachOtherNeverFail) {
  const fs::path dir = testing::ScratchDir();
  constexpr int kTries = 20, kProcesses = 6;
  int failed = 0;
  for (int t = 0; t < kTries; ++t) {
    const fs::path db = dir / Str("h", t, ".sqlite");
    const auto start = SteadyClock::now() + std::chrono::milliseconds(100);
    std::vector<pid_t> children;
    for (int p = 0; p < kProcesses; ++p) {
      const pid_t pid = ::fork();
      ASSERT_GE(pid, 0);
      if (pid == 0) {
        std::this_thread::sleep_until(start);  // all at once
        int rc = 0;
        try {
          History h(db);
          HistoryRecord r;
          r.key = {Str("P", p), "aa", "bb", "cc"};
          r.output_dir = Str("/out/P", p);
          h.Record(r);
        } catch (const std::exception& e) {
          std::fprintf(stderr, "process %d: %s\n", p, e.what());
          rc = 1;
        }
        std::_Exit(rc);
      }
      children.push_back(pid);
    }
    for (pid_t pid : children) {
      int status = 0;
      ::waitpid(pid, &status, 0);
      failed += !(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    }
    const History h(db);
    EXPECT_EQ(h.Count(), static_cast<size_t>(kProcesses)) << db;
    EXPECT_TRUE(h.VerifyChain().intact) << db;
  }
  EXPECT_EQ(failed, 0) << "of " << kTries * kProcesses << " processes";
}

// Issue 32: one statement run on the SQLite file `db` as something other than lensqc would.
void Tamper(const fs::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
  char* message = nullptr;
  EXPECT_EQ(sqlite3_exec(h, sql.c_str(), nullptr, nullptr, &message), SQLITE_OK)
      << (message ? message : "");
  sqlite3_free(message);
  sqlite3_close(h);
}

HistoryRecord ChainedLens(int i) {
  HistoryRecord r;
  r.key = {Str("L", i), "aa", Str("m", i), "oo"};
  r.verdict = i % 2 ? Verdict::kPass : Verdict::kFail;
  r.reason = Str("reason ", i);
  r.figures.Set("rms_um", 0.25 * i);
  r.figures.Set("points_read", 100 + i);
  r.output_dir = Str("/out/lenses/L", i);
  r.outputs_json = Str(R"({"result.json":")", std::string(64, static_cast<char>('0' + i)), R"("})");
  return r;
}

TEST(HistoryChain, NamesTheFirstRowChangedDeletedOrInsertedOutOfOrder) {
  const fs::path dir = testing::ScratchDir();
  const fs::path db = dir / "h.sqlite";
  std::vector<std::string> hashes = {""};
  {
    History h(db);
    for (int i = 1; i <= 4; ++i) EXPECT_EQ(h.Record(ChainedLens(i)), i);
    for (const HistoryRecord& r : h.All()) {
      EXPECT_EQ(r.prev_sha256, hashes.back()) << r.row_id;  // each follows the one before
      EXPECT_EQ(r.row_sha256.size(), 64u);
      hashes.push_back(r.row_sha256);
    }
    const ChainVerification v = h.VerifyChain();
    EXPECT_TRUE(v.intact) << v.problem;
    EXPECT_EQ(v.rows, 4u);
    EXPECT_EQ(v.head_sha256, hashes[4]);
  }
  HistoryOptions reader;
  reader.read_only = true;
  int copies = 0;
  auto verify = [&](const std::string& sql) {
    const fs::path copy = dir / Str("copy", ++copies, ".sqlite");
    fs::copy_file(db, copy);
    Tamper(copy, sql);
    return History(copy, reader).VerifyChain();
  };
  // A verdict, a figure, an output hash changed: that row is named.
  for (const auto& [sql, row] :
       {std::pair<std::string, long long>{"UPDATE checks SET verdict = 'pass' WHERE id = 2", 2},
        {"UPDATE checks SET rms_um = 0.5 WHERE id = 3", 3},
        {"UPDATE checks SET outputs_json = '{}' WHERE id = 4", 4},
        {"UPDATE checks SET operator_name = 'someone' WHERE id = 1", 1}}) {
    const ChainVerification v = verify(sql);
    EXPECT_FALSE(v.intact) << sql;
    EXPECT_EQ(v.row_id, row) << sql;
    EXPECT_NE(v.problem.find("changed"), std::string::npos) << v.problem;
    EXPECT_EQ(v.rows, static_cast<size_t>(row - 1)) << sql;
  }
  // A row deleted: the row after it is named as following a row that is gone.
  ChainVerification v = verify("DELETE FROM checks WHERE id = 2");
  EXPECT_EQ(v.row_id, 3);
  EXPECT_EQ(v.lens_id, "L3");
  EXPECT_NE(v.problem.find("deleted"), std::string::npos) << v.problem;
  v = verify("DELETE FROM checks WHERE id = 1");
  EXPECT_EQ(v.row_id, 2);
  // A row whose hash was removed, or made again to follow another row (a row inserted out of
  // order: its hash is right, its place is not).
  v = verify("UPDATE checks SET chain_schema = 0, row_sha256 = '' WHERE id = 3");
  EXPECT_EQ(v.row_id, 3);
  history_internal::StoredRow forged = history_internal::StoredRowOf(ChainedLens(4));
  history_internal::ChainRow(4, hashes[2], forged);
  v = verify(Str("UPDATE checks SET prev_sha256 = '", hashes[2], "', row_sha256 = '",
                 std::get<std::string>(forged[history_internal::ColumnIndex("row_sha256")]),
                 "' WHERE id = 4"));
  EXPECT_EQ(v.row_id, 4);
  EXPECT_NE(v.problem.find("out of order: it follows row 2, not row 3"), std::string::npos)
      << v.problem;
  // The ids are part of the content: renumbered rows are changed rows.
  v = verify("UPDATE checks SET id = id * 10");
  EXPECT_EQ(v.row_id, 10);
  EXPECT_NE(v.problem.find("changed"), std::string::npos) << v.problem;
  // The original file is untouched and still verifies.
  EXPECT_TRUE(History(db, reader).VerifyChain().intact);
}

TEST(HistoryReader, RefusesANewerSchemaOrAnotherDatabaseWithoutWritingOrLeavingFiles) {
  const fs::path dir = testing::ScratchDir();
  HistoryOptions reader;
  reader.read_only = true;
  const fs::path newer = dir / "newer.sqlite", other = dir / "other.sqlite";
  for (const auto& [path, sql] :
       {std::pair{newer, "PRAGMA journal_mode=WAL; CREATE TABLE checks (id INTEGER); PRAGMA "
                         "user_version=99;"},
        std::pair{other, "CREATE TABLE notes (text TEXT);"}}) {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(db, sql, nullptr, nullptr, nullptr), SQLITE_OK);
    sqlite3_close(db);
    const std::string before = Bytes(path);
    EXPECT_THROW(History(path, reader), IoError) << path;
    EXPECT_EQ(Bytes(path), before) << path;
    EXPECT_FALSE(fs::exists(path.string() + "-wal")) << path;
    EXPECT_FALSE(fs::exists(path.string() + "-shm")) << path;
  }
  // Nor does a writer that refuses a newer schema leave its -wal and -shm behind.
  EXPECT_THROW(History{newer}, IoError);
  EXPECT_FALSE(fs::exists(newer.string() + "-wal"));
  EXPECT_FALSE(fs::exists(newer.string() + "-shm"));
  // The migration refuses what is no history, and a missing file.
  EXPECT_THROW(MigrateHistory(other), IoError);
  EXPECT_THROW(MigrateHistory(dir / "none.sqlite"), IoError);
  EXPECT_FALSE(fs::exists(dir / "none.sqlite"));
  EXPECT_THROW(MigrateHistory("postgresql://db/lab"), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::qc
