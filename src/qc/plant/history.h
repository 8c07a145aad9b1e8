// The QC history: every check of a batch as one row of a database (time, input files and their
// SHA-256, resolved options, who and where, figures, verdict, reason, output folder). A row is the
// proof that a lens's outputs are complete: the batch writes it only after them, in its own
// transaction, so an interrupted batch resumes with exactly the lenses that have no row.
//
// The history is append-only: every check is a row, a forced re-check or another output folder
// adds one and never replaces an earlier one. A check is identified by its key (lens id, the two
// files' SHA-256 and the hash of the lensqc version and every resolved option but who and where);
// a batch skips a lens whose folder holds the outputs of an earlier row with the same key.
//
// Two stores behind one interface, chosen by the location: a path is an SQLite file (the
// default, one machine; several processes may write it at once), a URL starting with
// postgresql:// or postgres:// a PostgreSQL database (many stations writing into one; libpq reads
// the URL, its parameters such as sslmode, PGPASSFILE and the PG* environment). Schema version 6
// in both; an SQLite database of versions 1 to 5 is migrated when a writer (batch, watch, `lensqc
// history migrate`) opens it, with every row kept; a reader (trend) opens it read-only.
//
// Tamper evidence (schema 6): each row holds the SHA-256 of its content (every stored field, the
// hashes of the lens's output files) chained to the previous row's hash, in insertion order, one
// chain per database. The rows an older history had are chained when it is migrated: the chain
// shows they were not changed since, not before. VerifyChain walks it.
// A password (in the URL or from libpq's sources) never appears in a message or a row: the
// location is shown by MaskedLocation. SQLite and libpq types stay in the .cc files.
#pragma once

#include <atomic>
#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/clock.h"  // UtcNowIso: the one time format of the history and the outputs
#include "qc/check/check.h"
#include "qc/check/figures.h"

namespace lensqc::qc {

// What identifies a check for skip detection.
struct HistoryKey {
  std::string lens_id;
  std::string design_sha256;    // empty when the file could not be read
  std::string measured_sha256;  // empty when the file could not be read
  std::string options_sha256;   // of the lensqc version and HistoryRecord::options_json

  bool operator==(const HistoryKey&) const = default;
};

// One row.
struct HistoryRecord {
  HistoryKey key;
  long long row_id = 0;                   // the row's id, increasing with insertion; 0: no row
  std::string lensqc_version;             // that made the check ("" for rows before schema 2)
  std::string started_utc, finished_utc;  // ISO 8601, "2026-12-14T09:30:00Z"
  std::string design_path, measured_path;  // as given (absolute)
  // The design face's geometry hash (GeometrySha256; "" for rows before schema 5): the design
  // the lens is, whatever bytes its file's header holds.
  std::string design_geometry_sha256;
  std::string options_json;                // resolved options without the paths and lens id
                                           // (registration options included)
  // Who and where (--station, --operator, --job, --generator or the manifest's columns); "" when
  // not given. Not part of the key: the same lens checked at two stations is the same check.
  std::string station, operator_name, job, generator;
  Verdict verdict = Verdict::kError;
  std::string reason;                      // why the verdict (or why the lens could not be checked)
  // The figures the history holds as columns (the figures table's kInHistoryColumn rows:
  // deviation statistics, power deviation, counts, the check's time), by the table's names;
  // NaN for a real of an error.
  FigureValues figures;
  std::string output_dir;                  // the lens's output folder (absolute)
  // The lens-level figures by name (CheckFigureColumns): a JSON object of numbers or null.
  std::string figures_json = "{}";
  // The SHA-256 of the lens's output files as the check left them (OutputFileHashes): a JSON
  // object, file name to hash; "{}" for rows before schema 6 and a lens without outputs.
  std::string outputs_json = "{}";
  // The chain (filled by History::Record): the schema the row was hashed under (0: never),
  // the previous row's hash ("" for the first) and the hash of this row's content.
  int chain_schema = 0;
  std::string prev_sha256, row_sha256;
};

// The output files of a check in `dir` that exist (report.png, report.pdf, deviations.csv,
// result.json) with their SHA-256, as the JSON object HistoryRecord::outputs_json holds.
std::string OutputFileHashes(const std::filesystem::path& dir);

// An operator's decision on a check (issue 32): recorded beside it, never changing it.
enum class Decision { kAccept, kReject, kRecheck };
const char* ToString(Decision decision);  // "accept", "reject", "recheck"
// Throws InvalidInputError for anything else.
Decision DecisionFromString(const std::string& text);

// One disposition: an appended row of its own (table dispositions), chained like the checks.
struct Disposition {
  long long row_id = 0;       // its id among the dispositions (History::RecordDisposition)
  long long check_id = 0;     // the check row it decides on
  std::string check_sha256;   // that row's hash: the very content decided on
  std::string lens_id;        // that row's lens
  Decision decision = Decision::kRecheck;
  std::string reason, operator_name;  // why, and who decided (both required)
  std::string decided_utc;            // ISO 8601
  std::string lensqc_version;
  std::string prev_sha256, row_sha256;  // the chain of the dispositions (filled when recorded)
};

// What walking a history's chain found.
struct ChainVerification {
  size_t dispositions = 0;   // dispositions verified (their own chain, after the rows')
  size_t rows = 0;           // rows verified (all of them when intact)
  bool intact = true;
  long long row_id = 0;      // the first row where the chain breaks (when not intact)
  std::string lens_id;       // its lens
  std::string problem;       // what is wrong there, one sentence
  std::string head_sha256;   // the last verified row's hash: the whole history's fingerprint
  std::string dispositions_head_sha256;  // the last verified disposition's ("" if none)
};

// A filled record for a check that ran (times are the caller's).
HistoryRecord MakeHistoryRecord(const CheckResult& result, const HistoryKey& key,
                                const std::string& options_json, const std::string& started_utc,
                                const std::string& finished_utc,
                                const std::filesystem::path& output_dir);

// True when `location` names a PostgreSQL database (starts with postgresql:// or postgres://).
bool IsDatabaseUrl(const std::string& location);
// `location` fit to print: a URL's whole user information (user:password@, which ends at the
// last '@' before the first '/' after the scheme, since a password may hold an '@') as "***@",
// and a password= parameter as "password=***"; a path as it is.
std::string MaskedLocation(const std::string& location);

// How a history is opened.
struct HistoryOptions {
  // A reader (lensqc trend): an SQLite file is opened read-only and must exist with the current
  // schema (an older one is refused, naming `lensqc history migrate`); nothing is created,
  // migrated or written, and no -wal or -shm file is left beside it by this process. A
  // PostgreSQL history must have its tables, and the session is read-only.
  bool read_only = false;
  // PostgreSQL: the most seconds connecting may take, all of its hosts together (libpq's
  // connect_timeout; a connect_timeout in the URL or PGCONNECT_TIMEOUT wins, 0 there: none).
  int connect_timeout_s = 10;
  // PostgreSQL: the most seconds one statement may take: the session's statement_timeout on the
  // server, and the client's own wait for an answer (a server that accepts and never answers).
  int statement_timeout_s = 60;
  // When it becomes true (SIGTERM, Ctrl-C), a wait for the PostgreSQL server ends within
  // stop_grace_s with IoError and the connection is given up.
  const std::atomic<bool>* stop = nullptr;
  double stop_grace_s = 2.0;  // seconds each wait still gets after the stop (or after it began,
                              // if later: a lens finished after the stop is still recorded)
};

// An open history database. Thread-safe (one connection behind a mutex). Move-only.
// An SQLite history: its schema version before and after `lensqc history migrate`, and its rows.
struct MigrationResult {
  int from_version = 0, to_version = 0;
  size_t rows = 0;
};
// Migrates the SQLite history file `path` (which must exist) to the current schema in one
// transaction, every row kept; a current one is left as it is. Throws IoError (InvalidInputError
// for a URL: a PostgreSQL history has one schema version).
MigrationResult MigrateHistory(const std::filesystem::path& path);

// The two roles `lensqc history init` grants to on PostgreSQL (issue 32): stations record
// checks and dispositions and read what they need (SELECT, INSERT; never UPDATE or DELETE),
// readers (trend, auditors) only SELECT. Login users become members (GRANT role TO user).
struct HistoryRoles {
  std::string station = "lensqc_station";  // an SQL identifier: [a-z_][a-z0-9_]*
  std::string reader = "lensqc_reader";    // likewise
};
// What InitHistory did.
struct InitResult {
  bool postgres = false;
  std::vector<std::string> roles_created;  // the roles that did not exist before (NOLOGIN)
  size_t rows = 0;                         // rows the history already held
};
// Makes the history at `location` ready: its tables (as a writer's first use does; an older
// schema migrated) and, on PostgreSQL, the roles' grants (the roles created NOLOGIN if missing,
// which needs CREATEROLE; their earlier rights on the tables revoked first), in one transaction.
// The URL's user must own the tables. An SQLite file is created or migrated; its rights are the
// file system's. Throws IoError, InvalidInputError for a role name that is no identifier.
InitResult InitHistory(const std::filesystem::path& location, const HistoryRoles& roles,
                       const HistoryOptions& options = {});

class History {
 public:
  // Opens or creates the database. A path: an SQLite file (and its folder) in WAL mode, the table
  // created if needed and a version 1 to 3 table migrated (in one transaction, every row kept).
  // A URL (IsDatabaseUrl): a PostgreSQL connection, the table created on first use. With
  // options.read_only nothing is created or migrated (HistoryOptions). Throws IoError naming the
  // file or the masked URL (not a database, locked, not writable, cannot connect, no answer in
  // time, stopped, newer schema; older schema or no history when read-only).
  explicit History(const std::filesystem::path& location, const HistoryOptions& options = {});
  ~History();
  History(History&&) noexcept;
  History& operator=(History&&) noexcept;
  History(const History&) = delete;
  History& operator=(const History&) = delete;

  // Appends the row in one transaction and returns its id. Throws IoError.
  long long Record(const HistoryRecord& record);
  // The latest row of `key`, if any. Throws IoError.
  std::optional<HistoryRecord> Find(const HistoryKey& key) const;
  // The latest row whose output_dir is `output_dir`: the check whose outputs that folder holds
  // (when only batches write it). Throws IoError.
  std::optional<HistoryRecord> LatestInFolder(const std::string& output_dir) const;
  // Number of rows. Throws IoError.
  size_t Count() const;
  // Every row in insertion order. Throws IoError.
  std::vector<HistoryRecord> All() const;
  // Every row's hash recomputed and its link to the previous row checked, then the
  // dispositions' the same way and each against the row it decides on. Throws IoError.
  ChainVerification VerifyChain() const;
  // Appends a disposition (decided_utc and lensqc_version as given) chained to the latest one;
  // its check_id must be a row of this history whose hash is check_sha256. Returns its id.
  // Throws IoError (InvalidInputError for a check that is not there).
  long long RecordDisposition(const Disposition& disposition);
  // Every disposition in insertion order. Throws IoError.
  std::vector<Disposition> Dispositions() const;
  // The location as given, a URL's password masked (MaskedLocation).
  const std::filesystem::path& Path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace lensqc::qc
