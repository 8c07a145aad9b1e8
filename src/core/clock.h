// Wall-clock times as written into every output (result.json, reports, the history, the batch
// summary): ISO 8601 in UTC with seconds, e.g. "2026-12-14T09:30:00Z".
#pragma once

#include <chrono>
#include <string>

namespace lensqc {

// `time` as ISO 8601 UTC, whole seconds ("2026-12-14T09:30:00Z").
std::string IsoUtc(std::chrono::system_clock::time_point time);

// The current time, as IsoUtc.
std::string UtcNowIso();

}  // namespace lensqc
