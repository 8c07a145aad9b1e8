// The one parallel loop of lensqc: contiguous index ranges on a few std::threads, the caller's
// thread working too, and a worker's exception rethrown on the caller's thread.
#pragma once

#include <algorithm>
#include <cstddef>
#include <functional>
#include <vector>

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

// std::sort of `v` on all cores for a scanner's millions: eight fixed stretches (by size, not
// by the thread count) sorted at once, then merged pairwise, so that even equivalent elements
// end in the same order on any machine (the order std::sort gives where no two are equivalent).
// Fewer than 8 * 65 536 elements: std::sort itself.
template <class T, class Less = std::less<T>>
void ParallelSort(std::vector<T>& v, Less less = Less()) {
  constexpr size_t kStretches = 8, kFromElements = kStretches * 65536;
  const size_t n = v.size();
  if (n < kFromElements) {
    std::sort(v.begin(), v.end(), less);
    return;
  }
  const auto at = [&](size_t k) { return v.begin() + static_cast<std::ptrdiff_t>(k * n / kStretches); };
  ParallelFor(kStretches, [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) std::sort(at(k), at(k + 1), less);
  }, {.min_items_per_thread = 1, .chunk = 1});
  for (size_t width = 1; width < kStretches; width *= 2)
    ParallelFor(kStretches / (2 * width), [&](size_t begin, size_t end) {
      for (size_t m = begin; m < end; ++m) {
        const size_t k = 2 * width * m;
        std::inplace_merge(at(k), at(k + width), at(k + 2 * width), less);
      }
    }, {.min_items_per_thread = 1, .chunk = 1});
}

}  // namespace lensqc
