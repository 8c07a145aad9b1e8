// LogHold: lines logged on the holding thread wait in the hold and are written, in order and
// whole, when replayed; other threads' lines are not held.
#include "core/log.h"

#include <gtest/gtest.h>

#include <thread>

namespace lensqc {
namespace {

TEST(LogHold, KeepsThisThreadsLinesUntilReplayed) {
  const LogLevel before = GetLogLevel();
  SetLogLevel(LogLevel::kInfo);
  std::vector<LogHold::Line> kept;
  ::testing::internal::CaptureStderr();
  std::thread([&] {
    LogHold hold;
    LogInfo("first ", 1);
    LogDebug("dropped by the level");
    LogWarning("second");
    std::thread([] { LogInfo("another thread's line"); }).join();
    kept = hold.Take();
    LogInfo("after the take, still held");
  }).join();
  const std::string while_held = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(while_held, "lensqc: info: another thread's line\n");
  ASSERT_EQ(kept.size(), 2u);

  ::testing::internal::CaptureStderr();
  LogHold::Replay(kept);
  LogInfo("not held");
  EXPECT_EQ(::testing::internal::GetCapturedStderr(),
            "lensqc: info: first 1\nlensqc: warning: second\nlensqc: info: not held\n");
  SetLogLevel(before);
}

TEST(LogHold, NestedHoldsKeepLinesInTheInnermost) {
  const LogLevel before = GetLogLevel();
  SetLogLevel(LogLevel::kInfo);
  ::testing::internal::CaptureStderr();
  LogHold outer;
  LogInfo("outer");
  std::vector<LogHold::Line> inner_lines;
  {
    LogHold inner;
    LogInfo("inner");
    inner_lines = inner.Take();
  }
  LogInfo("outer again");
  const std::vector<LogHold::Line> outer_lines = outer.Take();
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
  ASSERT_EQ(inner_lines.size(), 1u);
  EXPECT_EQ(inner_lines[0].message, "inner");
  ASSERT_EQ(outer_lines.size(), 2u);
  EXPECT_EQ(outer_lines[1].message, "outer again");
  SetLogLevel(before);
}

}  // namespace
}  // namespace lensqc
