// The cache folder is held to its budget, least recently used files first, and only its own files.
#include "core/cache_folder.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>

#include "core/atomic_file.h"
#include "test_util.h"

namespace lensqc {
namespace {

namespace fs = std::filesystem;

// A file of `bytes` bytes last used `age_s` seconds ago.
void Put(const fs::path& file, size_t bytes, int age_s) {
  std::ofstream(file, std::ios::binary) << std::string(bytes, 'x');
  fs::last_write_time(file, fs::file_time_type::clock::now() - std::chrono::seconds(age_s));
}

const std::string kTess = "0062fab6fd86f6cf-face0-55aa6aada91dac69.tess";
const std::string kBrep = "design-" + std::string(64, 'a') + ".step.brep";

// The name of tessellation `i` (0..9) of a design, as TessellationKey::FileName makes them.
std::string Tess(int i) {
  return "0062fab6fd86f6cf-face0-55aa6aada91dac6" + std::to_string(i) + ".tess";
}

TEST(CacheFolder, OnlyItsOwnFilesAreCacheFiles) {
  EXPECT_TRUE(IsCacheFileName(kTess));
  EXPECT_TRUE(IsCacheFileName("/c/0062fab6fd86f6cf-face12-55aa6aada91dac69.tess"));
  EXPECT_TRUE(IsCacheFileName("/c/" + kBrep));
  EXPECT_TRUE(IsCacheFileName("design-" + std::string(64, '0') + ".iges.brep"));
  EXPECT_FALSE(IsCacheFileName("notes.txt"));
  EXPECT_FALSE(IsCacheFileName("shape.brep"));       // not a translated design of ours
  EXPECT_FALSE(IsCacheFileName("design-0a1b.step.brep"));  // a user's export, not a digest
  EXPECT_FALSE(IsCacheFileName("lens.tess"));
  EXPECT_FALSE(IsCacheFileName("0062FAB6FD86F6CF-face0-55aa6aada91dac69.tess"));
  EXPECT_FALSE(IsCacheFileName("0062fab6fd86f6cf-face-55aa6aada91dac69.tess"));
  // A writer's temporary beside its target (core/atomic_file.h): never another process's to take.
  EXPECT_FALSE(IsCacheFileName(TemporaryFile("/c/" + kTess).Path()));
  EXPECT_FALSE(IsCacheFileName(TemporaryFile("/c/" + kBrep).Path()));
}

TEST(CacheFolder, AFolderWithinItsBudgetIsLeftAlone) {
  const fs::path dir = testing::ScratchDir();
  Put(dir / Tess(0), 1000, 100);
  Put(dir / Tess(1), 1000, 10);
  const CacheTrimResult r = TrimCacheFolder(dir, 2000);
  EXPECT_EQ(r.files_removed, 0u);
  EXPECT_EQ(r.bytes_kept, 2000u);
  EXPECT_TRUE(fs::exists(dir / Tess(0)));
}

TEST(CacheFolder, PastItsBudgetTheLeastRecentlyUsedGoFirstDownToThreeQuarters) {
  const fs::path dir = testing::ScratchDir();
  Put(dir / Tess(2), 1000, 400);
  Put(dir / kBrep, 1000, 300);
  Put(dir / Tess(3), 1000, 200);
  Put(dir / Tess(4), 1000, 1);
  Put(dir / "mine.txt", 100000, 1000);  // not the cache's: neither counted nor removed
  Put(dir / "design-mine.step.brep", 100000, 1000);  // a user's own export there: the same
  Put(dir / (".lensqc.tmp-7-1-" + Tess(6)), 100000, 1000);  // a writer's temporary: the same
  MarkCacheFileUsed(dir / Tess(3));   // read just now: it stays
  const CacheTrimResult r = TrimCacheFolder(dir, 3000);  // 4000 bytes over 3000: keep <= 2250
  EXPECT_EQ(r.files_removed, 2u);
  EXPECT_EQ(r.bytes_removed, 2000u);
  EXPECT_EQ(r.bytes_kept, 2000u);
  EXPECT_FALSE(fs::exists(dir / Tess(2)));
  EXPECT_FALSE(fs::exists(dir / kBrep));
  EXPECT_TRUE(fs::exists(dir / Tess(3)));
  EXPECT_TRUE(fs::exists(dir / Tess(4)));
  EXPECT_TRUE(fs::exists(dir / "mine.txt"));
  EXPECT_TRUE(fs::exists(dir / "design-mine.step.brep"));
  EXPECT_TRUE(fs::exists(dir / (".lensqc.tmp-7-1-" + Tess(6))));
}

TEST(CacheFolder, AMissingFolderIsNoError) {
  const CacheTrimResult r = TrimCacheFolder(testing::ScratchDir() / "absent", 1);
  EXPECT_EQ(r.files_removed, 0u);
  EXPECT_NO_THROW(TrimCacheFolderNowAndThen(testing::ScratchDir() / "absent"));
  EXPECT_NO_THROW(MarkCacheFileUsed(testing::ScratchDir() / Tess(5)));
}

TEST(CacheFolder, TrimsAtMostOnceAnIntervalAcrossProcesses) {
  const fs::path dir = testing::ScratchDir();
  TrimCacheFolderNowAndThen(dir);  // the first trim leaves the shared marker
  ASSERT_TRUE(fs::exists(dir / ".lensqc-trimmed"));
  const auto marked = fs::last_write_time(dir / ".lensqc-trimmed");
  TrimCacheFolderNowAndThen(dir);  // within the interval: nothing done, the marker unchanged
  EXPECT_EQ(fs::last_write_time(dir / ".lensqc-trimmed"), marked);
  // A marker older than the interval: trimmed again, the marker renewed.
  fs::last_write_time(dir / ".lensqc-trimmed",
                      marked - std::chrono::seconds(kCacheTrimIntervalS + 1));
  TrimCacheFolderNowAndThen(dir);
  EXPECT_GT(fs::last_write_time(dir / ".lensqc-trimmed"), marked - std::chrono::seconds(1));
}

TEST(CacheFolder, TheBudgetDefaultsTo2GiB) {
  if (std::getenv("LENSQC_CACHE_MAX_MB")) GTEST_SKIP() << "LENSQC_CACHE_MAX_MB is set";
  EXPECT_EQ(CacheBudgetBytes(), kDefaultCacheBudgetMb << 20);
}

}  // namespace
}  // namespace lensqc
