// The one parallel loop: every index once, fixed chunks, a worker's exception on the caller.
#include "core/parallel.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <mutex>
#include <random>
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

// A scanner's millions sorted on all cores: std::sort's order for a total order, at any size
// around the stretches' threshold and with an odd count; equivalent elements (a partial key)
// keep one order, the same from one call to the next.
TEST(ParallelSort, GivesStdSortsOrder) {
  std::mt19937_64 rng(3);
  for (const size_t n : {size_t{1000}, size_t{8} * 65536 - 1, size_t{8} * 65536 + 7, size_t{1} << 21}) {
    std::vector<uint64_t> v(n);
    for (uint64_t& x : v) x = rng() % (n / 3 + 1);  // many equal values
    std::vector<uint64_t> expected = v;
    std::sort(expected.begin(), expected.end());
    ParallelSort(v);
    EXPECT_EQ(v, expected) << n;
  }
  std::vector<std::pair<int, int>> pairs(size_t{1} << 20);
  for (size_t i = 0; i < pairs.size(); ++i) pairs[i] = {static_cast<int>(rng() % 100), static_cast<int>(i)};
  const auto by_first = [](const auto& a, const auto& b) { return a.first < b.first; };
  std::vector<std::pair<int, int>> again = pairs;
  ParallelSort(pairs, by_first);
  ParallelSort(again, by_first);
  EXPECT_EQ(pairs, again);
  EXPECT_TRUE(std::is_sorted(pairs.begin(), pairs.end(), by_first));
}

}  // namespace
}  // namespace lensqc
