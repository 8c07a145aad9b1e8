// lensqc: ophthalmic lens metrology QA. A thin table of subcommands over the library.
#include <cerrno>
#include <cstring>
#include <exception>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "cli/large_pages.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/process_heap.h"

namespace {

struct Command {
  const char* name;
  const char* summary;
  std::function<int(const std::vector<std::string>&)> run;
};

const std::vector<Command>& Commands() {
  static const std::vector<Command> commands = {
      {"check", "check one lens: register, deviation from the design, verdict, report",
       lensqc::cli::RunCheck},
      {"batch", "factory QC of many lenses: parallel, resumable, history database, index.html",
       lensqc::cli::RunBatch},
      {"trend", "SPC control charts, capability and yield per day from a QC history",
       lensqc::cli::RunTrend},
      {"history", "history init|migrate|verify|list --db: set up, migrate, verify, list",
       lensqc::cli::RunHistory},
      {"pair", "a right and a left lens of one job: prism imbalance at their PRPs (ANSI Z80.1)",
       lensqc::cli::RunPair},
      {"verify", "a lens's output folder against the history row that recorded it (hashes)",
       lensqc::cli::RunVerify},
      {"disposition", "an operator's accept/reject/recheck of a lens's check, appended",
       lensqc::cli::RunDisposition},
      {"watch", "measuring-station mode: check every measurement file that arrives in a folder",
       lensqc::cli::RunWatch},
      {"curvature", "curvature and surface-power maps (PNG, CSV) of a design or a measurement",
       lensqc::cli::RunCurvature},
      {"info", "list the faces of a design file and the one lensqc would check",
       lensqc::cli::RunInfo},
      {"tessellate", "tessellate a design at chord tolerances (levels of detail) into meshes",
       lensqc::cli::RunTessellate},
      {"register", "register two surfaces or range scans by depth buffer (the paper's first use)",
       lensqc::cli::RunRegister},
      {"make-sample", "write synthetic sample designs and measurements with their truth",
       lensqc::cli::RunMakeSample},
      {"tables", "reference tables of the docs: options, tolerance-file keys, manifest columns",
       lensqc::cli::RunTables},
  };
  return commands;
}

void PrintHelp(std::ostream& out) {
  out << "usage: lensqc COMMAND [options]   (lensqc COMMAND --help for a command's options)\n\n"
         "lensqc " LENSQC_VERSION
         " checks manufactured spectacle-lens surfaces against their NURBS design.\n\ncommands:\n";
  for (const Command& c : Commands()) out << "  " << c.name << "\n      " << c.summary << "\n";
  out << "\nexit codes: 0 success or pass, 1 fail or indeterminate, 2 could not be done\n";
}

// What the command printed must have reached standard output: a result piped into a full disk or
// a closed pipe is a failure of the job, not a silent success.
int CheckedStdout(int code) {
  std::cout.flush();
  if (std::cout) return code;
  lensqc::LogError("cannot write to standard output: ", std::strerror(errno));
  return lensqc::cli::kExitError;
}

}  // namespace

int main(int argc, char** argv) {
  // Before any thread starts (core/process_heap.h says why); the large blocks' advice where the
  // heap's policy applies (cli/large_pages.h).
  lensqc::cli::AdviseLargeBlocks(lensqc::UseHugePageHeap().applied);
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty()) {
    PrintHelp(std::cerr);
    return lensqc::cli::kExitError;
  }
  const std::string name = args.front();
  if (name == "--help" || name == "-h" || name == "help") {
    PrintHelp(std::cout);
    return CheckedStdout(lensqc::cli::kExitOk);
  }
  if (name == "--version") {
    std::cout << "lensqc " LENSQC_VERSION "\n";
    return CheckedStdout(lensqc::cli::kExitOk);
  }
  for (const Command& c : Commands()) {
    if (name != c.name) continue;
    args.erase(args.begin());
    try {
      return CheckedStdout(c.run(args));
    } catch (const lensqc::cli::UsageError& e) {
      lensqc::LogError(e.what());
    } catch (const lensqc::Error& e) {
      lensqc::LogError(e.what());
    } catch (const std::exception& e) {
      lensqc::LogError("internal error: ", e.what());
    }
    return lensqc::cli::kExitError;
  }
  lensqc::LogError("unknown command '", name, "' (see lensqc --help)");
  return lensqc::cli::kExitError;
}
