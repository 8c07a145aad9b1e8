// The one parallel loop: every index once, fixed chunks, a worker's exception on the caller.
#include "core/parallel.h"

#include <gtest/gtest.h>

#include <atomic>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

namespace lensqc {
namespace {

TEST(ParallelFor, HandlesEveryIndexExactlyOnce) {
  for (size_t threads : {1, 2, 3, 8}) {
    const size_t n = 10007;
    std::vector<std::atomic<int>> seen(n);
    ParallelFor(n, [&](size_t b, size_t e) {
      for (size_t i = b; i < e; ++i) ++seen[i];
    }, {.max_threads = threads, .min_items_per_thread = 1});
    for (size_t i = 0; i < n; ++i) ASSERT_EQ(seen[i], 1) << "index " << i << ", " << threads;
  }
}

TEST(ParallelFor, NothingToDoCallsNothing) {
  bool called = false;
  ParallelFor(0, [&](size_t, size_t) { called = true; });
  EXPECT_FALSE(called);
}

TEST(ParallelFor, ChunksAreFixedWhateverTheThreadCount) {
  for (size_t threads : {1, 2, 5}) {
    std::mutex m;
    std::set<std::pair<size_t, size_t>> ranges;
    ParallelFor(1000, [&](size_t b, size_t e) {
      std::lock_guard<std::mutex> lock(m);
      ranges.insert({b, e});
    }, {.max_threads = threads, .min_items_per_thread = 1, .chunk = 300});
    const std::set<std::pair<size_t, size_t>> want = {{0, 300}, {300, 600}, {600, 900}, {900, 1000}};
    EXPECT_EQ(ranges, want) << threads << " threads";
  }
}

TEST(ParallelFor, FewItemsStayOnTheCallersThread) {
  const std::thread::id caller = std::this_thread::get_id();
  std::atomic<bool> elsewhere{false};
  ParallelFor(100, [&](size_t, size_t) {
    if (std::this_thread::get_id() != caller) elsewhere = true;
  }, {.max_threads = 4, .min_items_per_thread = 256});
  EXPECT_FALSE(elsewhere);
}

TEST(ParallelFor, RethrowsAWorkersExceptionOnTheCallersThread) {
  // Every chunk but the first throws, so on 4 threads some throw on worker threads; the caller
  // gets one of them after all threads joined, and later chunks are not started.
  std::atomic<int> calls{0};
  try {
    ParallelFor(4000, [&](size_t b, size_t) {
      ++calls;
      if (b > 0) throw std::runtime_error("chunk at " + std::to_string(b));
    }, {.max_threads = 4, .min_items_per_thread = 1, .chunk = 10});
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("chunk at "), std::string::npos);
  }
  EXPECT_LT(calls.load(), 400);
}

TEST(ParallelFor, RethrowsFromTheOnlyThreadToo) {
  EXPECT_THROW(ParallelFor(10, [](size_t, size_t) { throw std::logic_error("x"); },
                           {.max_threads = 1}),
               std::logic_error);
}

}  // namespace
}  // namespace lensqc
