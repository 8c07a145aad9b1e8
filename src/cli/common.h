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

// Writes pretty JSON atomically.
void WriteJson(const nlohmann::json& j, const std::filesystem::path& path);

}  // namespace lensqc::cli
