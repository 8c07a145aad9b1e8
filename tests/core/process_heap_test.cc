// UseHugePageHeap changes how memory is got, never what a program sees: blocks of every size are
// usable and keep their contents, from several threads, after the policy is set.
#include "core/process_heap.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <thread>
#include <vector>

namespace lensqc {
namespace {

TEST(ProcessHeap, BlocksOfEverySizeWorkAfterThePolicyFromSeveralThreads) {
  const HeapPolicy policy = UseHugePageHeap(size_t{64} << 20);
  EXPECT_FALSE(policy.note.empty());
  if (policy.applied) {
    EXPECT_LE(policy.huge_page_advised_bytes, size_t{64} << 20) << policy.note;
  } else {
    EXPECT_EQ(policy.huge_page_advised_bytes, 0u);
  }
  auto churn = [](int seed) {
    for (size_t size : {size_t{16}, size_t{4096}, size_t{300} << 10, size_t{24} << 20}) {
      std::vector<unsigned char> a(size, static_cast<unsigned char>(seed));
      std::vector<unsigned char> b(a);
      a.assign(a.size(), 0);
      ASSERT_EQ(b.front(), static_cast<unsigned char>(seed));
      ASSERT_EQ(b.back(), static_cast<unsigned char>(seed));
    }
  };
  std::vector<std::thread> threads;
  for (int t = 0; t < 3; ++t) threads.emplace_back(churn, t + 1);
  churn(7);
  for (std::thread& t : threads) t.join();
}

// The advised range grows on request, by address space alone, and blocks in it work.
TEST(ProcessHeap, TheAdvisedRangeGrowsOnRequest) {
  const HeapPolicy policy = UseHugePageHeap(size_t{64} << 20);
  const size_t before = GrowHugePageHeap(0);
  if (!policy.applied) {
    EXPECT_EQ(GrowHugePageHeap(size_t{256} << 20), 0u);
    return;
  }
  if (policy.huge_page_advised_bytes == 0) GTEST_SKIP() << policy.note;  // THP off here
  const size_t after = GrowHugePageHeap(before + (size_t{192} << 20));
  EXPECT_GE(after, before + (size_t{190} << 20));
  EXPECT_LE(after, before + (size_t{200} << 20));
  EXPECT_EQ(GrowHugePageHeap(after / 2), after);  // never shrinks
  std::vector<unsigned char> big(size_t{150} << 20, 3);
  EXPECT_EQ(big[big.size() / 2], 3);
}

TEST(ProcessHeap, AUsersGlibcTunablesAreLeftAlone) {
  setenv("GLIBC_TUNABLES", "glibc.malloc.arena_max=2", 1);
  const HeapPolicy policy = UseHugePageHeap();
  unsetenv("GLIBC_TUNABLES");
  EXPECT_FALSE(policy.applied);
  EXPECT_EQ(policy.huge_page_advised_bytes, 0u);
  EXPECT_FALSE(policy.note.empty());
}

}  // namespace
}  // namespace lensqc
