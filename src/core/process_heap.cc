#include "core/process_heap.h"

#include <malloc.h>
#include <sys/resource.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <utility>
#include <limits>

#include "core/log.h"

namespace lensqc {
#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
namespace {

constexpr uintptr_t kHugePage = uintptr_t{2} << 20;
bool policy_applied = false;  // UseHugePageHeap's settings are made (growth may follow)
size_t advised_bytes = 0;     // of the heap, so far

// Advises the heap's 2 MiB-aligned pages in [begin, end) for huge pages; returns their bytes.
size_t AdviseHeap(uintptr_t begin, uintptr_t end) {
  begin = (begin + kHugePage - 1) & ~(kHugePage - 1);
  end &= ~(kHugePage - 1);
  if (end <= begin || madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE) != 0)
    return 0;
  return end - begin;
}

// Extends the main heap's top by about `bytes` of address space (M_TOP_PAD applies to the
// extension a block larger than the top makes; the block freed, the top keeps it): the range
// it added, empty when the heap did not grow (RLIMIT_AS, or the policy's settings not made).
std::pair<uintptr_t, uintptr_t> ExtendHeapTop(size_t bytes) {
  const auto before = reinterpret_cast<uintptr_t>(sbrk(0));
  if (mallopt(M_TOP_PAD, static_cast<int>(std::min<size_t>(bytes, size_t{1} << 30))) != 1)
    return {before, before};
  void* block = std::malloc(mallinfo2().keepcost + (size_t{1} << 20));
  asm volatile("" : : "r"(block) : "memory");  // the pair is the point: not to be optimised away
  std::free(block);
  mallopt(M_TOP_PAD, 64 << 20);
  const auto after = reinterpret_cast<uintptr_t>(sbrk(0));
  return {before, after > before ? after : before};
}

}  // namespace
#endif  // a sanitizer's allocator is its own: none of the above is used

HeapPolicy UseHugePageHeap(size_t reserve_bytes) {
  HeapPolicy policy;
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  (void)reserve_bytes;
  policy.note = "heap left as it is: a sanitizer's allocator is in use";
  return policy;
#else
  if (std::getenv("GLIBC_TUNABLES")) {
    policy.note = "heap left as it is: GLIBC_TUNABLES is set";
    return policy;
  }
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_ARENA_MAX, 1);
  mallopt(M_TRIM_THRESHOLD, -1);  // never: freed memory stays for the next block
  policy.applied = policy_applied = true;
  // One block beyond the heap's top makes malloc extend the heap by the block and the pad.
  if (reserve_bytes > 0) {
    const auto [begin, end] = ExtendHeapTop(std::min<size_t>(reserve_bytes, size_t{1} << 30));
    policy.huge_page_advised_bytes = advised_bytes = AdviseHeap(begin, end);
  }
  policy.note = policy.huge_page_advised_bytes > 0
                    ? Str("heap: one arena, ", policy.huge_page_advised_bytes >> 20,
                          " MiB advised for huge pages, freed memory kept")
                    : "heap: one arena, freed memory kept; the kernel took no huge-page advice";
  return policy;
#endif
}

size_t GrowHugePageHeap(size_t total_bytes) {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  (void)total_bytes;
  return 0;
#else
  if (!policy_applied) return advised_bytes;
  // Address space is not memory, but a limit on it (ulimit -v) counts it: half of what is left
  // under the limit at most, so that threads' stacks and libraries still fit.
  rlimit limit{};
  if (getrlimit(RLIMIT_AS, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY) {
    long pages = 0;
    if (FILE* f = std::fopen("/proc/self/statm", "r")) {
      if (std::fscanf(f, "%ld", &pages) != 1) pages = 0;
      std::fclose(f);
    }
    const size_t used = static_cast<size_t>(pages) * static_cast<size_t>(sysconf(_SC_PAGESIZE));
    const size_t room = limit.rlim_cur > used ? (limit.rlim_cur - used) / 2 : 0;
    total_bytes = std::min(total_bytes, advised_bytes + room);
  }
  while (advised_bytes < total_bytes) {
    const auto [begin, end] = ExtendHeapTop(total_bytes - advised_bytes);
    if (end <= begin) break;
    const size_t advised = AdviseHeap(begin, end);
    if (advised == 0) break;
    advised_bytes += advised;
  }
  return advised_bytes;
#endif
}

}  // namespace lensqc
