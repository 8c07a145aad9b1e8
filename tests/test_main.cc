// Shared test main: fixes every random seed so that a failure is reproducible, and keeps the log
// quiet unless LENSQC_TEST_VERBOSE is set. The lensqc commands the tests run keep their
// tessellation cache in the build's temporary folder, never in the user's ~/.cache. The process's
// scratch folder (test_util.h ScratchRoot) is removed when every test passed.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

#include "core/log.h"
#include "test_util.h"

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  std::srand(20261214);
  const std::filesystem::path cache =
      std::filesystem::temp_directory_path() / "lensqc-tests" / "xdg-cache";
  ::setenv("XDG_CACHE_HOME", cache.c_str(), 1);
  lensqc::SetLogLevel(std::getenv("LENSQC_TEST_VERBOSE") ? lensqc::LogLevel::kDebug
                                                          : lensqc::LogLevel::kError);
  const int failed = RUN_ALL_TESTS();
  std::error_code ec;
  if (!std::filesystem::exists(lensqc::testing::ScratchRoot(), ec)) return failed;
  const char* keep = std::getenv("LENSQC_TEST_KEEP");
  if (failed == 0 && !(keep && *keep && std::string(keep) != "0"))
    std::filesystem::remove_all(lensqc::testing::ScratchRoot(), ec);
  else
    std::fprintf(stderr, "test files kept in %s\n", lensqc::testing::ScratchRoot().c_str());
  return failed;
}
