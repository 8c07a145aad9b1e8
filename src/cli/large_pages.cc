// The lensqc executable's global operator new: blocks of 2 MiB (a huge page) and more (a scan's
// points, their foot points, per-point fields) are advised to the kernel as transparent huge
// pages before they are first touched, so a million points fault in 2 MiB pages instead of 4 KiB
// ones (the kernel's default "madvise" mode gives huge pages only where asked). Everything else
// is plain malloc, and every block, advised or not, goes back with free (to the heap, which keeps
// it: core/process_heap.h).
//
// Why here: a check of a million points allocates and first touches about 1.5 GB over its run,
// beyond the main heap's advised range (its first GiB, or a scanner's check's estimate:
// core/process_heap.h); at 4 KiB a page that was some 400 000 page faults, 0.4-0.5 s of a 5.8 s check on a
// 2-core machine (glibc's own switch, GLIBC_TUNABLES=glibc.malloc.hugetlb=1, does the same but
// can only be set before the process starts). Only the executable carries it: the libraries and
// their tests allocate as usual. It is on only where main() turns it on, after the heap policy
// applied (AdviseLargeBlocks); under a sanitizer the replacement is not built at all, so that its
// allocator and its new/delete checks are its own.
#include "cli/large_pages.h"

#include <sys/mman.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <cstdlib>
#include <new>

namespace {

std::atomic<bool> advise{false};

}  // namespace

namespace lensqc::cli {

void AdviseLargeBlocks(bool on) { advise.store(on, std::memory_order_relaxed); }

}  // namespace lensqc::cli

#if !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)

namespace {

constexpr std::size_t kAdviseFromBytes = std::size_t{2} << 20;
constexpr std::uintptr_t kPageBytes = 4096;

void* Allocate(std::size_t bytes) noexcept {
  void* p = std::malloc(bytes == 0 ? 1 : bytes);
  if (p && bytes >= kAdviseFromBytes && advise.load(std::memory_order_relaxed)) {
    // madvise wants a page-aligned start; the kernel uses huge pages on the 2 MiB-aligned parts
    // of the range. A refusal (THP off, an old kernel) leaves ordinary pages: not an error.
    const auto begin = (reinterpret_cast<std::uintptr_t>(p) + kPageBytes - 1) & ~(kPageBytes - 1);
    const auto end = (reinterpret_cast<std::uintptr_t>(p) + bytes) & ~(kPageBytes - 1);
    if (end > begin) madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
  }
  return p;
}

void* AllocateOrThrow(std::size_t bytes) {
  for (;;) {
    if (void* p = Allocate(bytes)) return p;
    std::new_handler handler = std::get_new_handler();
    if (!handler) throw std::bad_alloc();
    handler();
  }
}

// The nothrow forms behave as the throwing ones would (the new_handler loop), null for bad_alloc.
void* AllocateOrNull(std::size_t bytes) noexcept {
  try {
    return AllocateOrThrow(bytes);
  } catch (...) {
    return nullptr;
  }
}

}  // namespace

void* operator new(std::size_t bytes) { return AllocateOrThrow(bytes); }
void* operator new[](std::size_t bytes) { return AllocateOrThrow(bytes); }
void* operator new(std::size_t bytes, const std::nothrow_t&) noexcept { return AllocateOrNull(bytes); }
void* operator new[](std::size_t bytes, const std::nothrow_t&) noexcept { return AllocateOrNull(bytes); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }

#endif
