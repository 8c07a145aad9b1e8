// The files of a check's output folder (written by WriteCheckOutputs, declared in check.h).
#pragma once

#include <filesystem>
#include <vector>

namespace lensqc::qc {

// report.png, deviations.csv and result.json in `dir`: what WriteCheckOutputs writes (an error
// result only result.json; the other two are then removed), so that a caller can refuse an
// output folder where one of them is an input before the check runs.
std::vector<std::filesystem::path> CheckOutputPaths(const std::filesystem::path& dir);

}  // namespace lensqc::qc
