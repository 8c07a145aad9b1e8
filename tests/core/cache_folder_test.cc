// The cache folder is held to its budget, least recently used files first, and only its own files.
#include "core/cache_folder.h"

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <string>

#include "test_util.h"

namespace lensqc {
namespace {

namespace fs = std::filesystem;

// A file of `bytes` bytes last used `age_s` seconds ago.
void Put(const fs::path& file, size_t bytes, int age_s) {
  std::ofstream(file, std::ios::binary) << std::string(bytes, 'x');
  fs::last_write_time(file, fs::file_time_type::clock::now() - std::chrono::seconds(age_s));
}

TEST(CacheFolder, OnlyItsOwnFilesAreCacheFiles) {
  EXPECT_TRUE(IsCacheFileName("0062fab6fd86f6cf-face0-55aa6aada91dac69.tess"));
  EXPECT_TRUE(IsCacheFileName("/c/design-0a1b.step.brep"));
  EXPECT_FALSE(IsCacheFileName("notes.txt"));
  EXPECT_FALSE(IsCacheFileName("shape.brep"));  // not a translated design of ours
  EXPECT_FALSE(IsCacheFileName(".lensqc.tmp-12-3-a.tess.partial"));
}

TEST(CacheFolder, AFolderWithinItsBudgetIsLeftAlone) {
  const fs::path dir = testing::ScratchDir();
  Put(dir / "a.tess", 1000, 100);
  Put(dir / "b.tess", 1000, 10);
  const CacheTrimResult r = TrimCacheFolder(dir, 2000);
  EXPECT_EQ(r.files_removed, 0u);
  EXPECT_EQ(r.bytes_kept, 2000u);
  EXPECT_TRUE(fs::exists(dir / "a.tess"));
}

TEST(CacheFolder, PastItsBudgetTheLeastRecentlyUsedGoFirstDownToThreeQuarters) {
  const fs::path dir = testing::ScratchDir();
  Put(dir / "oldest.tess", 1000, 400);
  Put(dir / "design-old.step.brep", 1000, 300);
  Put(dir / "used.tess", 1000, 200);
  Put(dir / "newest.tess", 1000, 1);
  Put(dir / "mine.txt", 100000, 1000);  // not the cache's: neither counted nor removed
  MarkCacheFileUsed(dir / "used.tess");   // read just now: it stays
  const CacheTrimResult r = TrimCacheFolder(dir, 3000);  // 4000 bytes over 3000: keep <= 2250
  EXPECT_EQ(r.files_removed, 2u);
  EXPECT_EQ(r.bytes_removed, 2000u);
  EXPECT_EQ(r.bytes_kept, 2000u);
  EXPECT_FALSE(fs::exists(dir / "oldest.tess"));
  EXPECT_FALSE(fs::exists(dir / "design-old.step.brep"));
  EXPECT_TRUE(fs::exists(dir / "used.tess"));
  EXPECT_TRUE(fs::exists(dir / "newest.tess"));
  EXPECT_TRUE(fs::exists(dir / "mine.txt"));
}

TEST(CacheFolder, AMissingFolderIsNoError) {
  const CacheTrimResult r = TrimCacheFolder(testing::ScratchDir() / "absent", 1);
  EXPECT_EQ(r.files_removed, 0u);
  EXPECT_NO_THROW(TrimCacheFolderNowAndThen(testing::ScratchDir() / "absent"));
  EXPECT_NO_THROW(MarkCacheFileUsed(testing::ScratchDir() / "absent.tess"));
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
