// The lensqc subcommands. Each parses its own arguments, calls the library, and returns the exit
// code: 0 success (a check passed), 1 a check failed or is indeterminate, 2 the job could not be
// done (bad usage, unreadable or invalid input, I/O failure) with one line on stderr.
#pragma once

#include <string>
#include <vector>

#include "cli/args.h"
#include "nurbs/design.h"

namespace lensqc::qc {
struct CheckOptions;
}

namespace lensqc::cli {

inline constexpr int kExitOk = 0;
inline constexpr int kExitFail = 1;
inline constexpr int kExitError = 2;

// Adds --quiet and --verbose to a command's options and applies them after parsing.
void AddLoggingOptions(Args& args);
void ApplyLoggingOptions(const Args& args);

int RunCheck(const std::vector<std::string>& argv);
int RunMakeSample(const std::vector<std::string>& argv);
int RunCurvature(const std::vector<std::string>& argv);
int RunTessellate(const std::vector<std::string>& argv);
int RunInfo(const std::vector<std::string>& argv);
int RunRegister(const std::vector<std::string>& argv);
int RunBatch(const std::vector<std::string>& argv);
int RunTrend(const std::vector<std::string>& argv);
int RunHistory(const std::vector<std::string>& argv);
int RunVerify(const std::vector<std::string>& argv);
int RunDisposition(const std::vector<std::string>& argv);
int RunWatch(const std::vector<std::string>& argv);
int RunTables(const std::vector<std::string>& argv);
int RunPair(const std::vector<std::string>& argv);  // issue 30

// The options of a check other than its input files and lens id, shared by check and batch.
void AddCheckSettingsOptions(Args& args);
// Those options resolved (paths and lens id left empty, not yet validated). Throws UsageError,
// InvalidInputError (a tolerance file).
qc::CheckOptions CheckSettingsFrom(const Args& args);

// --face from a command's options, validated.
nurbs::DesignReadOptions DesignOptionsFrom(const Args& args);

}  // namespace lensqc::cli
