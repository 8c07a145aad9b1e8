// Crash containment around OpenCASCADE (nurbs/occt_guard.h): a signal inside the guarded work
// becomes an InvalidInputError naming the file, every time, and the process's own signal actions
// are back in place afterwards.
#include "nurbs/occt_guard.h"

#include <gtest/gtest.h>
#include <sys/mman.h>
#include <unistd.h>

#include <csignal>
#include <thread>

#include "core/errors.h"

namespace lensqc::nurbs::internal {
namespace {

std::string MessageOf(const std::function<void()>& work) {
  try {
    RunContainingCrashes("lens.step", work);
  } catch (const InvalidInputError& e) {
    return e.what();
  }
  return "";
}

TEST(OcctGuard, RaisedSegvBecomesAnErrorNamingTheFile) {
  // Twice: the first contained crash must not leave SIGSEGV blocked or its handler gone.
  for (int i = 0; i < 2; ++i) {
    const std::string m = MessageOf([] { std::raise(SIGSEGV); });
    EXPECT_EQ(m.rfind("lens.step: OpenCASCADE crashed reading it", 0), 0u) << m;
  }
}

TEST(OcctGuard, RealAccessViolationIsContained) {
  const long page = sysconf(_SC_PAGESIZE);
  void* p = mmap(nullptr, page, PROT_NONE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  ASSERT_NE(p, MAP_FAILED);
  const std::string m = MessageOf([p] { (void)*static_cast<volatile int*>(p); });
  munmap(p, page);
  EXPECT_NE(m.find("OpenCASCADE crashed reading it"), std::string::npos) << m;
  EXPECT_NE(m.find("SIGSEGV"), std::string::npos) << m;
}

TEST(OcctGuard, FloatingPointTrapIsContained) {
  // OCCT turns SIGFPE into a numeric Standard_Failure rather than an OSD_Signal.
  const std::string m = MessageOf([] { std::raise(SIGFPE); });
  EXPECT_EQ(m.rfind("lens.step: OpenCASCADE ", 0), 0u) << m;
  EXPECT_NE(m.find("SIGFPE"), std::string::npos) << m;
}

TEST(OcctGuard, LensqcErrorsPassThroughUnchanged) {
  EXPECT_EQ(MessageOf([] { throw InvalidInputError("lens.step: the file holds no face"); }),
            "lens.step: the file holds no face");
}

TEST(OcctGuard, RestoresTheProcesssSignalActions) {
  struct sigaction before {}, after {};
  sigaction(SIGSEGV, nullptr, &before);
  sigaction(SIGINT, nullptr, &after);
  const auto int_before = after.sa_handler;
  RunContainingCrashes("lens.step", [] {});
  MessageOf([] { std::raise(SIGSEGV); });
  sigaction(SIGSEGV, nullptr, &after);
  EXPECT_EQ(reinterpret_cast<void*>(after.sa_sigaction),
            reinterpret_cast<void*>(before.sa_sigaction));
  EXPECT_EQ((after.sa_flags & SA_SIGINFO), (before.sa_flags & SA_SIGINFO));
  sigaction(SIGINT, nullptr, &after);
  EXPECT_EQ(reinterpret_cast<void*>(after.sa_handler), reinterpret_cast<void*>(int_before));
}

// OCCT's parser recurses once per nesting level: the read runs on a thread whose stack holds far
// more than a default 8 MB thread stack (here 100 000 frames of 1 KiB, about 100 MB).
int Recurse(int depth) {
  volatile char frame[1024];
  frame[0] = static_cast<char>(depth);
  if (depth == 0) return frame[0];
  return Recurse(depth - 1) + frame[0] % 2;
}

TEST(OcctGuard, ReadsRunOnALargeStack) {
  int result = -1;
  RunContainingCrashes("lens.step", [&] { result = Recurse(100000); });
  EXPECT_GE(result, 0);
}

// Containment is for the thread reading the design: a crash in another thread at the same time
// (a batch worker) still takes the process down, loudly, instead of being mistaken for a bad file
// or ending in OCCT's exit(1). It dies by a signal: SIGSEGV, or SIGABRT where ASan reports it
// (scripts/sanitize.sh sets abort_on_error=1).
TEST(OcctGuardDeathTest, AnotherThreadsCrashIsNotContained) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        RunContainingCrashes("lens.step", [] {
          std::thread other([] { std::raise(SIGSEGV); });
          other.join();
        });
        std::exit(0);
      },
      [](int status) { return WIFSIGNALED(status); }, "");
}

}  // namespace
}  // namespace lensqc::nurbs::internal
