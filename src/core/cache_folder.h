// The on-disk cache folder (design tessellations, translated STEP/IGES shapes) is held to a size
// budget, so that a station that checks a new freeform design with every lens never fills its
// disk: past the budget the files used least recently are removed. A file read from the cache is
// marked used (its modification time set to now), so what a station keeps using stays. Only the
// cache's own files are ever removed, by their exact names ("<16 hex>-face<K>-<16 hex>.tess",
// "design-<64 hex>.step.brep" or ".iges.brep"); anything else in the folder (a writer's
// temporary, a user's own file) is left alone and not counted.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>

namespace lensqc {

// The budget: $LENSQC_CACHE_MAX_MB mebibytes where it is a whole number from 1 to 10^7, else
// kDefaultCacheBudgetMb (an invalid value is a warning, once).
constexpr std::uintmax_t kDefaultCacheBudgetMb = 2048;
std::uintmax_t CacheBudgetBytes();

// Whether `name` is one of the cache's own files (a tessellation or a translated design).
bool IsCacheFileName(const std::filesystem::path& name);

// Marks `file` used now (its modification time); errors are ignored (a read-only cache).
void MarkCacheFileUsed(const std::filesystem::path& file);

struct CacheTrimResult {
  size_t files_removed = 0;
  std::uintmax_t bytes_removed = 0;
  std::uintmax_t bytes_kept = 0;  // the cache's own files left
};

// When the cache's own files in `dir` take more than `budget_bytes`, removes them least recently
// used first until they take at most three quarters of it (room for the next designs before the
// next trim). Files another process removes meanwhile, or that cannot be removed, are skipped;
// never throws.
CacheTrimResult TrimCacheFolder(const std::filesystem::path& dir, std::uintmax_t budget_bytes);

// After a write into the cache: trims `dir` to CacheBudgetBytes() unless it was trimmed in the
// last kCacheTrimIntervalS seconds (a marker file's time, shared by every process using the
// folder), so that listing a large folder is not every cold check's cost. Never throws.
constexpr int kCacheTrimIntervalS = 300;
void TrimCacheFolderNowAndThen(const std::filesystem::path& dir);

}  // namespace lensqc
