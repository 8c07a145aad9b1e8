// Shared test main: fixes every random seed so that a failure is reproducible, and keeps the log
// quiet unless LENSQC_TEST_VERBOSE is set.
#include <gtest/gtest.h>

#include <cstdlib>
#include <random>

#include "core/log.h"

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  std::srand(20261214);
  lensqc::SetLogLevel(std::getenv("LENSQC_TEST_VERBOSE") ? lensqc::LogLevel::kDebug
                                                          : lensqc::LogLevel::kError);
  return RUN_ALL_TESTS();
}
