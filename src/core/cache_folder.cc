#include "core/cache_folder.h"

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include "core/log.h"

namespace lensqc {
namespace {

namespace fs = std::filesystem;

constexpr char kTrimMarker[] = ".lensqc-trimmed";

bool IsLowerHex(char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); }

// Takes `n` characters that all satisfy `ok` from the front of `rest`.
bool Take(std::string_view& rest, size_t n, bool (*ok)(char)) {
  if (rest.size() < n) return false;
  for (size_t i = 0; i < n; ++i)
    if (!ok(rest[i])) return false;
  rest.remove_prefix(n);
  return true;
}

// Takes `word` from the front of `rest`.
bool Take(std::string_view& rest, std::string_view word) {
  if (rest.substr(0, word.size()) != word) return false;
  rest.remove_prefix(word.size());
  return true;
}

// Takes one or more decimal digits from the front of `rest`.
bool TakeDigits(std::string_view& rest) {
  size_t n = 0;
  while (n < rest.size() && rest[n] >= '0' && rest[n] <= '9') ++n;
  rest.remove_prefix(n);
  return n > 0;
}

}  // namespace

std::uintmax_t CacheBudgetBytes() {
  static const std::uintmax_t bytes = [] {
    const char* text = std::getenv("LENSQC_CACHE_MAX_MB");
    std::uintmax_t mb = kDefaultCacheBudgetMb;
    if (text && *text) {
      std::uintmax_t v = 0;
      const char* end = text + std::strlen(text);
      const auto [at, ec] = std::from_chars(text, end, v);
      if (ec == std::errc() && at == end && v >= 1 && v <= 10'000'000)
        mb = v;
      else
        LogWarning("LENSQC_CACHE_MAX_MB=", text,
                   " is not a whole number of MiB from 1 to 10000000; the cache folder keeps to ",
                   kDefaultCacheBudgetMb, " MiB");
    }
    return mb << 20;
  }();
  return bytes;
}

bool IsCacheFileName(const fs::path& name) {
  const std::string s = name.filename().string();
  std::string_view rest = s;
  // A tessellation: "<16 hex>-face<K>-<16 hex>.tess" (TessellationKey::FileName).
  if (Take(rest, 16, IsLowerHex) && Take(rest, "-face") && TakeDigits(rest) && Take(rest, "-") &&
      Take(rest, 16, IsLowerHex) && rest == ".tess")
    return true;
  // A translated design: "design-<64 hex>.step.brep" or ".iges.brep" (nurbs/design_io.cc).
  rest = s;
  return Take(rest, "design-") && Take(rest, 64, IsLowerHex) &&
         (rest == ".step.brep" || rest == ".iges.brep");
}

void MarkCacheFileUsed(const fs::path& file) {
  std::error_code ec;
  fs::last_write_time(file, fs::file_time_type::clock::now(), ec);
}

CacheTrimResult TrimCacheFolder(const fs::path& dir, std::uintmax_t budget_bytes) {
  struct Entry {
    fs::file_time_type used;
    std::uintmax_t bytes;
    fs::path path;
  };
  std::vector<Entry> entries;
  CacheTrimResult r;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (!IsCacheFileName(it->path())) continue;
    std::error_code e;
    if (!it->is_regular_file(e)) continue;
    const std::uintmax_t bytes = it->file_size(e);
    if (e) continue;
    const fs::file_time_type used = it->last_write_time(e);
    if (e) continue;
    entries.push_back({used, bytes, it->path()});
    r.bytes_kept += bytes;
  }
  if (r.bytes_kept <= budget_bytes) return r;
  std::sort(entries.begin(), entries.end(),
            [](const Entry& a, const Entry& b) { return a.used < b.used; });
  const std::uintmax_t target = budget_bytes / 4 * 3;
  for (const Entry& e : entries) {
    if (r.bytes_kept <= target) break;
    std::error_code re;
    const bool removed = fs::remove(e.path, re);
    if (re) continue;  // not removable: still there, still counted
    r.bytes_kept -= e.bytes;  // removed now, or by another process's trim meanwhile
    if (!removed) continue;
    ++r.files_removed;
    r.bytes_removed += e.bytes;
  }
  LogDebug(dir.string(), ": cache over its ", budget_bytes >> 20, " MiB: removed ", r.files_removed,
           " files used least recently (", r.bytes_removed >> 20, " MiB)");
  return r;
}

void TrimCacheFolderNowAndThen(const fs::path& dir) {
  const fs::path marker = dir / kTrimMarker;
  std::error_code ec;
  const fs::file_time_type last = fs::last_write_time(marker, ec);
  const auto now = fs::file_time_type::clock::now();
  if (!ec && now - last < std::chrono::seconds(kCacheTrimIntervalS) && last <= now) return;
  // The marker first: a second process arriving meanwhile leaves the trim to this one.
  if (ec) std::ofstream(marker).close();
  fs::last_write_time(marker, now, ec);
  TrimCacheFolder(dir, CacheBudgetBytes());
}

}  // namespace lensqc
