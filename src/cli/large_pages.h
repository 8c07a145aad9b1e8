// The lensqc executable's global operator new (large_pages.cc): blocks of 2 MiB and more advised
// for transparent huge pages, once main() has turned it on where core/process_heap.h's policy
// applies (not under a sanitizer, not where the user set GLIBC_TUNABLES).
#pragma once

namespace lensqc::cli {

void AdviseLargeBlocks(bool on);

}  // namespace lensqc::cli
