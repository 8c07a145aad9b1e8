// Helpers shared by the subcommands: logging flags, list parsing, JSON of lensqc types.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "cli/args.h"
#include "core/rigid3.h"

namespace lensqc::cli {

// "1,2.5,-3" -> {1, 2.5, -3}; throws UsageError naming the option if not exactly `count`
// numbers (count 0: any number, at least one).
std::vector<double> ParseNumberList(const std::string& option, const std::string& text,
                                    size_t count = 0);

// A file that a command will write, with how the user named it ("--correction-out", "--out's
// result.json").
struct NamedOutput {
  std::filesystem::path path;
  std::string given_as;
};

// Refuses two outputs that are the same file (hard and symbolic links included): a run must not
// write one of its files over another. Throws UsageError naming both as given.
void RequireDistinctOutputs(const std::vector<NamedOutput>& outputs);

// Refuses, before any work, outputs that cannot be written as asked, so that a run never does
// the work and then fails half-way through its writes: an output that is a folder, whose folder
// is missing or is not a folder, or where no file can be created (a read-only folder, /proc):
// each output's folder is tried by creating and removing a temporary file in it. A device
// (/dev/null) is written in place and not tried. Throws UsageError naming the output as given.
void RequireWritableOutputs(const std::vector<NamedOutput>& outputs);

// Writes pretty JSON atomically.
void WriteJson(const nlohmann::json& j, const std::filesystem::path& path);

}  // namespace lensqc::cli
