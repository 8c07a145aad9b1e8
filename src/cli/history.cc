// lensqc history migrate: the one command that changes an older SQLite history's schema (a
// reader such as trend opens a history read-only and refuses an older one; issue 27.7).
#include <iostream>

#include "cli/commands.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/plant/history.h"

namespace lensqc::cli {

int RunHistory(const std::vector<std::string>& argv) {
  if (argv.empty() || argv[0] != "migrate") {
    if (!argv.empty() && (argv[0] == "--help" || argv[0] == "-h")) {
      std::cout << "usage: lensqc history migrate --db PATH\n\n"
                   "Migrates an SQLite QC history to this lensqc's schema (see 'lensqc history "
                   "migrate --help').\n";
      return kExitOk;
    }
    throw UsageError("history needs the subcommand 'migrate' (lensqc history migrate --db PATH)");
  }
  Args args("history migrate",
            "Migrates the SQLite QC history --db (a batch's OUT/history.sqlite) to this lensqc's\n"
            "schema in one transaction, every row kept; a history already current is left as it\n"
            "is. batch and watch migrate the history they write themselves; trend only reads and\n"
            "refuses an older one. A PostgreSQL history has one schema version: nothing to do.");
  args.Option("db", "PATH", "the history database (an SQLite file; it must exist)");
  AddLoggingOptions(args);
  if (!args.Parse({argv.begin() + 1, argv.end()})) return kExitOk;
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
              << m.to_version << ", " << m.rows << " rows kept\n";
  return kExitOk;
}

}  // namespace lensqc::cli
