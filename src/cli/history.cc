// lensqc history migrate: the one command that changes an older SQLite history's schema (a
// reader such as trend opens a history read-only and refuses an older one; issue 27.7).
// lensqc history verify: the history's chain walked (issue 32); lensqc verify DIR: a lens's
// output folder against the row that recorded it.
#include <filesystem>
#include <iostream>
#include <map>
#include <optional>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "core/clock.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/check/check.h"
#include "qc/plant/history.h"

namespace lensqc::cli {
namespace {

namespace fs = std::filesystem;

int RunMigrate(const std::vector<std::string>& argv) {
  Args args("history migrate",
            "Migrates the SQLite QC history --db (a batch's OUT/history.sqlite) to this lensqc's\n"
            "schema in one transaction, every row kept; a history already current is left as it\n"
            "is. batch and watch migrate the history they write themselves; trend only reads and\n"
            "refuses an older one. A PostgreSQL history has one schema version: nothing to do.");
  args.Option("db", "PATH", "the history database (an SQLite file; it must exist)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("db")) throw UsageError("history migrate needs --db PATH");
  const std::string db = args.Get("db");
  qc::MigrationResult m;
  try {
    m = qc::MigrateHistory(db);
  } catch (const IoError& e) {
    throw IoError(Str("--db ", e.what()));
  }
  if (m.from_version == m.to_version)
    std::cout << db << ": schema version " << m.to_version << " already, " << m.rows
              << " rows: nothing to migrate\n";
  else
    std::cout << db << ": migrated from schema version " << m.from_version << " to "
              << m.to_version << ", " << m.rows << " rows kept (chained from now on)\n";
  return kExitOk;
}

// An existing history opened read-only: verifying never creates, migrates or writes one.
qc::History OpenExisting(const std::string& db) {
  std::error_code ec;
  if (!qc::IsDatabaseUrl(db) && !fs::is_regular_file(db, ec))
    throw IoError(Str("--db ", db, ": no such history database"));
  qc::HistoryOptions options;
  options.read_only = true;
  try {
    return qc::History(db, options);
  } catch (const IoError& e) {
    throw IoError(Str("--db ", e.what()));
  }
}

// Prints the chain's state; true when intact.
bool ReportChain(const qc::History& history) {
  const qc::ChainVerification v = history.VerifyChain();
  const std::string where = history.Path().string();
  if (v.intact) {
    std::cout << where << ": " << v.rows << " rows verified, the chain is intact"
              << (v.rows ? Str(" (head ", v.head_sha256, ")") : std::string());
    if (v.dispositions)
      std::cout << "; " << v.dispositions << " dispositions verified (head "
                << v.dispositions_head_sha256 << ")";
    std::cout << "\n";
    return true;
  }
  std::cout << where << ": " << v.problem << (v.lens_id.empty() ? "" : Str("; lens '", v.lens_id, "'"))
            << " (" << v.rows << " rows and " << v.dispositions << " dispositions before it "
            << "verified)\n";
  return false;
}

int RunVerifyHistory(const std::vector<std::string>& argv) {
  Args args("history verify",
            "Walks the QC history's chain: every row's SHA-256 recomputed from its content and\n"
            "checked against the previous row's. Exit 0: every row verified (their number and\n"
            "the head hash are printed; keep the head elsewhere to see later rows removed). Exit\n"
            "1: the first row changed, deleted before or inserted out of order is named.");
  args.Option("db", "FILE|URL", "the history (an SQLite file or a postgresql:// URL)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("db")) throw UsageError("history verify needs --db FILE|URL");
  return ReportChain(OpenExisting(args.Get("db"))) ? kExitOk : kExitFail;
}

int RunInit(const std::vector<std::string>& argv) {
  Args args("history init",
            "Makes the QC history --db ready: its tables (an older schema migrated) and, on\n"
            "PostgreSQL, the grants of two roles in one transaction: stations SELECT and INSERT\n"
            "(checks, dispositions; never UPDATE or DELETE), readers SELECT only. A missing role\n"
            "is created NOLOGIN (the URL's user then needs CREATEROLE); login users are made its\n"
            "members (GRANT lensqc_station TO station_a). The URL's user must own the tables.\n"
            "Passwords come from the URL, PGPASSFILE or PGPASSWORD and are never shown.");
  args.Option("db", "FILE|URL", "the history (a postgresql:// URL; an SQLite file is created)");
  args.Option("station-role", "NAME", "the stations' role", "lensqc_station");
  args.Option("reader-role", "NAME", "the readers' role", "lensqc_reader");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("db")) throw UsageError("history init needs --db FILE|URL");
  const qc::HistoryRoles roles{args.Get("station-role"), args.Get("reader-role")};
  qc::InitResult r;
  try {
    r = qc::InitHistory(args.Get("db"), roles);
  } catch (const IoError& e) {
    throw IoError(Str("--db ", e.what()));
  }
  const std::string shown = qc::MaskedLocation(args.Get("db"));
  if (!r.postgres) {
    std::cout << shown << ": SQLite history ready, " << r.rows << " rows (no roles: the file "
              << "system's rights are its rights)\n";
    return kExitOk;
  }
  std::cout << shown << ": history ready, " << r.rows << " rows; " << roles.station
            << ": SELECT, INSERT; " << roles.reader << ": SELECT";
  for (const std::string& role : r.roles_created) std::cout << "; created role " << role;
  std::cout << "\n";
  return kExitOk;
}

// One line per check row, each disposition of it on the lines below.
int RunList(const std::vector<std::string>& argv) {
  Args args("history list",
            "Prints the QC history --db: one line per check (row id, finish time, lens, verdict,\n"
            "station, operator, reason), each disposition of it indented below (its id, time,\n"
            "decision, who and why). The verdicts are as recorded; a disposition never changes one.");
  args.Option("db", "FILE|URL", "the history (an SQLite file or a postgresql:// URL)");
  args.Option("lens-id", "ID", "only the checks of this lens");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("db")) throw UsageError("history list needs --db FILE|URL");
  const qc::History history = OpenExisting(args.Get("db"));
  std::map<long long, std::vector<qc::Disposition>> decided;
  for (qc::Disposition& d : history.Dispositions()) decided[d.check_id].push_back(std::move(d));
  for (const qc::HistoryRecord& r : history.All()) {
    if (args.Has("lens-id") && r.key.lens_id != args.Get("lens-id")) continue;
    std::cout << "row " << r.row_id << "  " << r.finished_utc << "  " << r.key.lens_id << "  "
              << ToString(r.verdict) << "  station '" << r.station << "'  operator '"
              << r.operator_name << "'  " << r.reason << "\n";
    for (const qc::Disposition& d : decided[r.row_id])
      std::cout << "    disposition " << d.row_id << "  " << d.decided_utc << "  "
                << ToString(d.decision) << " by '" << d.operator_name << "': " << d.reason << "\n";
  }
  return kExitOk;
}

}  // namespace

// lensqc disposition: an operator's decision on a lens's latest check, appended (issue 32).
int RunDisposition(const std::vector<std::string>& argv) {
  Args args("disposition",
            "Records an operator's decision on the latest check of a lens in the QC history: an\n"
            "appended, chained record that names the check row (and its hash) it decides on.\n"
            "The check's verdict is never changed; history list, trend and the batch index show\n"
            "both.");
  args.Option("db", "FILE|URL", "the history (an SQLite file that exists, or a postgresql:// URL)");
  args.Option("lens-id", "ID", "the lens whose latest check is decided on");
  args.Option("decision", "accept|reject|recheck", "the decision");
  args.Option("reason", "TEXT", "why (required, recorded as given)");
  args.Option("operator", "NAME", "who decides (required)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  for (const char* name : {"db", "lens-id", "decision", "reason", "operator"})
    if (args.Get(name).empty()) throw UsageError(Str("disposition needs --", name));
  qc::Disposition d;
  try {
    d.decision = qc::DecisionFromString(args.Get("decision"));
  } catch (const InvalidInputError& e) {
    throw UsageError(Str("--decision: ", e.what()));
  }
  OpenExisting(args.Get("db"));  // refuses a missing file before a writer would create it
  qc::History history(args.Get("db"));
  std::optional<qc::HistoryRecord> check;
  for (qc::HistoryRecord& r : history.All())
    if (r.key.lens_id == args.Get("lens-id")) check = std::move(r);
  if (!check)
    throw IoError(Str("--lens-id ", args.Get("lens-id"), ": no check of that lens in ",
                      history.Path().string()));
  d.check_id = check->row_id;
  d.check_sha256 = check->row_sha256;
  d.lens_id = check->key.lens_id;
  d.reason = args.Get("reason");
  d.operator_name = args.Get("operator");
  d.decided_utc = UtcNowIso();
  d.lensqc_version = LENSQC_VERSION;
  const long long id = history.RecordDisposition(d);
  std::cout << history.Path().string() << ": disposition " << id << ": lens '" << d.lens_id
            << "' " << ToString(d.decision) << " by '" << d.operator_name << "' on row "
            << d.check_id << " (its verdict, " << ToString(check->verdict) << ", stays)\n";
  return kExitOk;
}

int RunHistory(const std::vector<std::string>& argv) {
  const std::string sub = argv.empty() ? "" : argv[0];
  if (sub == "migrate") return RunMigrate({argv.begin() + 1, argv.end()});
  if (sub == "verify") return RunVerifyHistory({argv.begin() + 1, argv.end()});
  if (sub == "list") return RunList({argv.begin() + 1, argv.end()});
  if (sub == "init") return RunInit({argv.begin() + 1, argv.end()});
  if (sub == "--help" || sub == "-h") {
    std::cout << "usage: lensqc history migrate --db PATH\n"
                 "       lensqc history verify --db FILE|URL\n"
                 "       lensqc history list --db FILE|URL [--lens-id ID]\n"
                 "       lensqc history init --db URL [--station-role NAME] [--reader-role NAME]\n\n"
                 "migrate: an SQLite QC history to this lensqc's schema; verify: its chain of row\n"
                 "hashes walked; list: its checks and their dispositions; init: the tables and\n"
                 "the roles' grants (see 'lensqc history SUBCOMMAND --help').\n";
    return kExitOk;
  }
  throw UsageError("history needs a subcommand: 'migrate', 'verify', 'list' or 'init' (lensqc "
                   "history --help)");
}

// lensqc verify DIR: each output file the folder's latest row hashed, compared with the file.
int RunVerify(const std::vector<std::string>& argv) {
  Args args("verify",
            "Checks a lens's output folder (OUT/lenses/ID) against the history row that recorded\n"
            "it: every file the row hashed (report.png, report.pdf, deviations.csv, result.json)\n"
            "must still have its SHA-256, and the history's chain must verify. Exit 1 names each\n"
            "file changed or missing since, or the first broken row.");
  args.Positional("DIR", "the lens's output folder");
  args.Option("db", "FILE|URL", "the history (default: DIR/../../history.sqlite, a batch's)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  std::error_code ec;
  const fs::path dir = fs::weakly_canonical(fs::absolute(args.Get("DIR")), ec);
  if (ec || !fs::is_directory(dir, ec)) throw IoError(Str(args.Get("DIR"), ": no such folder"));
  const std::string db =
      args.Has("db") ? args.Get("db") : (dir.parent_path().parent_path() / "history.sqlite").string();
  const qc::History history = OpenExisting(db);
  const std::optional<qc::HistoryRecord> row = history.LatestInFolder(dir.string());
  if (!row) throw IoError(Str(dir.string(), ": no row of ", history.Path().string(), " recorded this folder"));
  const nlohmann::json hashes = nlohmann::json::parse(row->outputs_json, nullptr, false);
  if (hashes.is_object() && hashes.empty() && row->chain_schema >= 6) {
    // A lens whose outputs could not be written (a full disk, issue 32): its row hashed none,
    // and the folder must hold none of a check's outputs.
    const bool none = qc::OutputFileHashes(dir) == "{}";
    std::cout << dir.string() << ": row " << row->row_id << " recorded no output files (lens '"
              << row->key.lens_id << "', " << ToString(row->verdict) << ": " << row->reason << ")"
              << (none ? "" : ", but the folder holds some: not that row's") << "\n";
    const bool chain = ReportChain(history);
    return none && chain ? kExitOk : kExitFail;
  }
  if (!hashes.is_object() || hashes.empty()) {
    std::cout << dir.string() << ": row " << row->row_id << " holds no hashes of its files (it "
              << "was recorded before schema 6)\n";
    return kExitFail;
  }
  size_t bad = 0;
  for (const auto& [name, sha] : hashes.items()) {
    const fs::path file = dir / name;
    const bool missing = !fs::is_regular_file(file, ec);
    if (missing || qc::Sha256File(file) != sha.get<std::string>()) {
      std::cout << file.string() << ": " << (missing ? "missing" : "changed") << " since row "
                << row->row_id << " recorded it\n";
      ++bad;
    }
  }
  if (!bad)
    std::cout << dir.string() << ": " << hashes.size() << " files as row " << row->row_id
              << " recorded them (lens '" << row->key.lens_id << "', " << ToString(row->verdict)
              << ")\n";
  const bool chain = ReportChain(history);
  return bad == 0 && chain ? kExitOk : kExitFail;
}

}  // namespace lensqc::cli
