// Shared test main: fixes every random seed so that a failure is reproducible, and keeps the log
// quiet unless LENSQC_TEST_VERBOSE is set. The lensqc commands the tests run keep their
// tessellation cache in the build's temporary folder, never in the user's ~/.cache.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <random>

#include "core/log.h"

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  std::srand(20261214);
  const std::filesystem::path cache =
      std::filesystem::temp_directory_path() / "lensqc-tests" / "xdg-cache";
  ::setenv("XDG_CACHE_HOME", cache.c_str(), 1);
  lensqc::SetLogLevel(std::getenv("LENSQC_TEST_VERBOSE") ? lensqc::LogLevel::kDebug
                                                          : lensqc::LogLevel::kError);
  return RUN_ALL_TESTS();
}
