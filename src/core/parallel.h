// The one parallel loop of lensqc: contiguous index ranges on a few std::threads, the caller's
// thread working too, and a worker's exception rethrown on the caller's thread.
#pragma once

#include <cstddef>
#include <functional>

namespace lensqc {

struct ParallelOptions {
  size_t max_threads = 0;             // threads at most, the caller's included; 0: one per hardware thread
  size_t min_items_per_thread = 256;  // fewer items than this per thread are not worth a thread
  // Items per call of the body; 0: one contiguous range per thread. With a chunk size the ranges
  // are [k * chunk, (k + 1) * chunk) whatever the thread count, so a per-chunk reduction gives the
  // same result on any machine.
  size_t chunk = 0;
};

// Runs body(begin, end) over [0, n): every index is handled by exactly one call, so results
// written per index do not depend on the thread count. When a call throws, no further ranges are
// started, all threads are joined and the first exception is rethrown on the caller's thread.
void ParallelFor(size_t n, const std::function<void(size_t, size_t)>& body,
                 const ParallelOptions& options = {});

}  // namespace lensqc
