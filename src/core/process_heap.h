// The process's heap, set for how lensqc allocates: a check touches some 100 MB of fresh memory
// (the page image, its fields, depth images, OCCT's and OpenCV's buffers) in short bursts from a
// few threads. With glibc's defaults every 4 KiB of it is a page fault, and on a virtual machine a
// fault costs about 10 us: 23 000 of them were a third of a 2 800-point check's 0.52 s.
//
// UseHugePageHeap, called first thing in main() (before any thread starts):
// - every block from the heap, never from a mmap of its own (M_MMAP_MAX 0), and freed memory
//   kept for the next block, never returned (M_TRIM_THRESHOLD -1), so a buffer freed and
//   allocated again is not faulted in again. On this project's virtual machine a page the
//   process gave back costs its first touch again, and that is the host's fault: 0.45 GB/s (a
//   10 M-point check's scanner-sized arrays, each a mmap of its own, came and went a dozen times);
// - the main heap extended once by `reserve_bytes` of address space (M_TOP_PAD; nothing is
//   resident until it is touched) and that range advised for transparent huge pages
//   (MADV_HUGEPAGE): a 2 MiB page is one fault where 512 small pages were 512. This is what glibc's
//   `glibc.malloc.hugetlb=1` tunable does, which can only be set from the environment before the
//   process starts; GrowHugePageHeap extends the advised range where a command knows it will
//   need more (a scanner's check);
// - one arena for every thread (M_ARENA_MAX 1, as glibc.malloc.arena_max=1 gives): memory one
//   thread freed is the next thread's, not fresh pages of another arena. The measurement read on
//   a thread of its own, the parallel loops' workers (new threads each time) and the output
//   writer otherwise each faulted in arenas of their own: a 2 800-point check 175 -> 156 ms, a
//   40 000-point one 0.49 -> 0.45 s, a million-point one 2.9 s / 496 MB -> 2.65 s / 361 MB. The
//   threads' small blocks come from their own caches (glibc's tcache), so its lock is rarely
//   waited on (an earlier build's 40 000-point check did wait on it, 1.70 against 1.42 s; this
//   one's is faster with it, as above).
// Nothing changes where the user set GLIBC_TUNABLES (theirs is the policy), under a sanitizer
// (its allocator is not glibc's), or where the kernel has transparent huge pages disabled (the
// madvise fails harmlessly). Memory beyond the advised range comes from the same heap in ordinary
// pages (the executable's operator new advises its blocks of 2 MiB and more, cli/large_pages.h).
// A long-running process (watch, batch) keeps its largest lens's memory for the next one.
#pragma once

#include <cstddef>
#include <string>

namespace lensqc {

struct HeapPolicy {
  bool applied = false;                // the mallopt settings were made
  size_t huge_page_advised_bytes = 0;  // heap address space advised for huge pages
  std::string note;                    // what was done, or why nothing was
};

// `reserve_bytes` is capped at 1 GiB (beyond it the heap grows in ordinary pages, or by
// GrowHugePageHeap).
HeapPolicy UseHugePageHeap(size_t reserve_bytes = size_t{1} << 30);

// Extends the heap's advised range to `total_bytes` (more address space, nothing resident) where
// UseHugePageHeap applied, by at most half of what a limit on the address space (ulimit -v)
// leaves; returns the heap's advised bytes (0 where the policy did not apply). Call it before
// other threads allocate (a check's, before it starts).
size_t GrowHugePageHeap(size_t total_bytes);

}  // namespace lensqc
