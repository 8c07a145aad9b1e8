#include "core/process_heap.h"

#include <malloc.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>

#include "core/log.h"

namespace lensqc {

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
  constexpr uintptr_t kHugePage = uintptr_t{2} << 20;
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_ARENA_MAX, 1);
  mallopt(M_TRIM_THRESHOLD, 512 << 20);
  policy.applied = true;
  // One block beyond the heap's top makes malloc extend the heap by the block and the pad.
  const int pad = static_cast<int>(std::min<size_t>(reserve_bytes, size_t{1} << 30));
  if (pad > 0 && mallopt(M_TOP_PAD, pad) == 1) {
    void* block = std::malloc(size_t{1} << 20);
    const uintptr_t begin = (reinterpret_cast<uintptr_t>(block) + kHugePage - 1) & ~(kHugePage - 1);
    std::free(block);
    const uintptr_t end = reinterpret_cast<uintptr_t>(sbrk(0)) & ~(kHugePage - 1);
    if (block && end > begin &&
        madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE) == 0)
      policy.huge_page_advised_bytes = end - begin;
  }
  mallopt(M_TOP_PAD, 64 << 20);
  policy.note = policy.huge_page_advised_bytes > 0
                    ? Str("heap: one arena, ", policy.huge_page_advised_bytes >> 20,
                          " MiB advised for huge pages, freed memory kept")
                    : "heap: one arena, freed memory kept; the kernel took no huge-page advice";
  return policy;
#endif
}

}  // namespace lensqc
