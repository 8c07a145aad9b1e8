// What a check of a point file will need in memory, before it is read (issue 31's
// --max-memory-mb): from the file's point count (a PLY header's vertex count; a text file's line
// count, comment lines included, so an upper bound) and the measured cost of a check per point.
#pragma once

#include <cstddef>
#include <filesystem>

#include "qc/check/check.h"

namespace lensqc::qc {

struct MemoryEstimate {
  size_t points = 0;      // the file's points (an upper bound for a text file)
  double file_mb = 0;     // the file's size (MiB)
  double estimate_mb = 0; // peak resident memory a check of it is expected to need (MiB)
};

// Counts the file's points without holding it (a PLY's header, a text file's lines) and applies
// the model 175 MiB + 340 bytes a point, and 64 MiB more where deviations.csv is written
// (`format`, as DeviationsFilesFor decides it: its text is formatted in blocks)
// (docs/performance.md gives its measurements).
// Throws IoError naming the file when it cannot be read, InvalidInputError for a bad PLY header.
MemoryEstimate EstimateCheckMemory(const std::filesystem::path& measured, DeviationsFormat format);

// The same model from a cheaper count, for sizing rather than refusing: a PLY's header, or a
// text file's size over the bytes a line of its first MiB (no pass over a scanner's file).
MemoryEstimate SampledCheckMemoryEstimate(const std::filesystem::path& measured,
                                          DeviationsFormat format);

// Throws InvalidInputError "FILE: a check of N points needs about M MB, more than
// --max-memory-mb L" when the estimate is over `limit_mb` (> 0; 0 is no limit).
void RequireMemoryWithin(const std::filesystem::path& measured, double limit_mb,
                         DeviationsFormat format);

}  // namespace lensqc::qc
