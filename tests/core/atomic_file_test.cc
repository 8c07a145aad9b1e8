#include "core/atomic_file.h"

#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <sstream>

#include "core/errors.h"
#include "core/log.h"
#include "test_util.h"

namespace lensqc {
namespace {
namespace fs = std::filesystem;

std::string Slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(AtomicFile, WritesWholeFileAndLeavesNoTemporary) {
  const fs::path dir = testing::ScratchDir();
  WriteFileAtomically(dir / "a.txt", "hello\n");
  EXPECT_EQ(Slurp(dir / "a.txt"), "hello\n");
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
}

TEST(AtomicFile, FailedWriterKeepsTheOldFile) {
  const fs::path dir = testing::ScratchDir();
  WriteFileAtomically(dir / "a.txt", "old");
  EXPECT_THROW(WriteFileAtomically(dir / "a.txt",
                                   [](std::ostream& out) {
                                     out << "half";
                                     throw IoError("boom");
                                   }),
               IoError);
  EXPECT_EQ(Slurp(dir / "a.txt"), "old");
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
}

TEST(AtomicFile, UnwritableFolderIsAnIoError) {
  EXPECT_THROW(WriteFileAtomically("/nonexistent-folder/x.txt", "x"), IoError);
  const fs::path dir = testing::ScratchDir();
  WriteFileAtomically(dir / "file", "x");
  EXPECT_THROW(EnsureDirectory(dir / "file"), IoError);
  EXPECT_NO_THROW(EnsureDirectory(dir / "a" / "b"));
  EXPECT_TRUE(fs::is_directory(dir / "a" / "b"));
}

TEST(AtomicFile, FullDiskIsAnIoErrorNamingTheFile) {
  // /dev/full is a device: written in place (never renamed over), and every write fails ENOSPC.
  try {
    WriteFileAtomically("/dev/full", std::string(1 << 16, 'x'));
    FAIL() << "no error";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/full: write failed: No space left"),
              std::string::npos)
        << e.what();
  }
  EXPECT_TRUE(fs::is_character_file("/dev/full"));
}

TEST(AtomicFile, FolderAsTargetIsAnIoError) {
  const fs::path dir = testing::ScratchDir();
  EXPECT_THROW(WriteFileAtomically(dir, "x"), IoError);
  EXPECT_TRUE(fs::is_directory(dir));
}

// A process id that surely belongs to no running process: a child that has exited and was reaped.
long DeadPid() {
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  int status = 0;
  ::waitpid(child, &status, 0);
  return child;
}

size_t Entries(const fs::path& dir) {
  return static_cast<size_t>(std::distance(fs::directory_iterator(dir), fs::directory_iterator()));
}

TEST(TemporaryFile, NamedBesideTheTargetAndRemovedUnlessReleased) {
  const fs::path dir = testing::ScratchDir();
  fs::path kept;
  {
    TemporaryFile t(dir / "report.png");
    EXPECT_EQ(t.Path().parent_path(), dir);
    EXPECT_EQ(t.Path().filename().string().rfind(Str(".lensqc.tmp-", ::getpid(), "-"), 0), 0u)
        << t.Path();
    EXPECT_NE(t.Path().filename().string().find("report.png"), std::string::npos);
    std::ofstream(t.Path()) << "x";
  }
  EXPECT_EQ(Entries(dir), 0u);
  {
    TemporaryFile t(dir / "a.txt");
    std::ofstream(t.Path()) << "x";
    fs::rename(t.Path(), dir / "a.txt");
    t.Release();
  }
  EXPECT_EQ(Slurp(dir / "a.txt"), "x");
  EXPECT_EQ(Entries(dir), 1u);
}

TEST(TemporaryFile, RegisteredTemporariesAreRemovedForASignal) {
  const fs::path dir = testing::ScratchDir();
  TemporaryFile t(dir / "x.csv");
  std::ofstream(t.Path()) << "half";
  RemoveRegisteredTemporaries();  // what the SIGINT / SIGTERM handler does first
  EXPECT_FALSE(fs::exists(t.Path()));
}

TEST(TemporaryFile, SigtermDuringAWriteLeavesNoTemporaryAndEndsByTheSignal) {
  const fs::path dir = testing::ScratchDir();
  const pid_t child = ::fork();
  if (child == 0) {
    // The child writes a file whose writer receives SIGTERM halfway (SIGTERM has its default
    // action in the test runner, so the writer's handler is installed).
    try {
      WriteFileAtomically(dir / "big.bin", [](std::ostream& out) {
        out << std::string(1 << 20, 'x');
        out.flush();
        ::raise(SIGTERM);
        out << "never";
      });
    } catch (...) {
    }
    ::_exit(3);  // not reached: the signal ends the child
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "exit status " << status;
  EXPECT_EQ(WTERMSIG(status), SIGTERM);
  EXPECT_EQ(Entries(dir), 0u);  // neither the temporary nor the target
}

TEST(StaleTemporaries, OnlyThoseOfEndedProcessesAndOnlyOurNames) {
  const fs::path dir = testing::ScratchDir();
  const long dead = DeadPid();
  const std::vector<std::string> stale = {
      Str(".lensqc.tmp-", dead, "-0-report.png"), Str(".tmp-", dead, "-report.png"),
      Str("..tmp-", dead, "-deviations.csv.tmp-", dead, "-1"), Str(".summary.csv.tmp-", dead, "-7")};
  const std::vector<std::string> kept = {
      Str(".lensqc.tmp-", ::getpid(), "-0-report.png"),  // a writer that is still running
      "report.png", "notes.tmp-12-3", ".hidden", Str(".tmp-", dead), "x.tmp-1-2",
      Str(".lensqc.tmp-", dead, "x")};
  for (const auto& n : stale) std::ofstream(dir / n) << "half";
  for (const auto& n : kept) std::ofstream(dir / n) << "keep";
  fs::create_directories(dir / Str(".tmp-", dead, "-folder"));
  fs::create_directories(dir / "sub");
  std::ofstream(dir / "sub" / Str(".tmp-", dead, "-report.png")) << "half";
  EXPECT_EQ(RemoveStaleTemporaries(dir), stale.size());
  for (const auto& n : stale) EXPECT_FALSE(fs::exists(dir / n)) << n;
  for (const auto& n : kept) EXPECT_TRUE(fs::exists(dir / n)) << n;
  EXPECT_TRUE(fs::exists(dir / Str(".tmp-", dead, "-folder")));
  EXPECT_TRUE(fs::exists(dir / "sub" / Str(".tmp-", dead, "-report.png")));  // not recursive
  EXPECT_EQ(RemoveStaleTemporaries(dir / "missing"), 0u);
}

TEST(RemoveAtomically, RemovesAFileAndLeavesNothingElse) {
  const fs::path dir = testing::ScratchDir();
  std::ofstream(dir / "report.png") << "old";
  RemoveAtomically(dir / "report.png");
  EXPECT_EQ(Entries(dir), 0u);
  EXPECT_NO_THROW(RemoveAtomically(dir / "report.png"));  // nothing there
  fs::create_directories(dir / "folder");
  RemoveAtomically(dir / "folder");  // not a file: left alone
  EXPECT_TRUE(fs::is_directory(dir / "folder"));
}

TEST(SameFile, ByInodeLinksAndCanonicalNames) {
  const fs::path dir = testing::ScratchDir();
  std::ofstream(dir / "m.xyz") << "1 2 3";
  fs::create_hard_link(dir / "m.xyz", dir / "hard.xyz");
  fs::create_symlink(dir / "m.xyz", dir / "soft.xyz");
  fs::create_directories(dir / "sub");
  EXPECT_TRUE(SameFile(dir / "m.xyz", dir / "hard.xyz"));
  EXPECT_TRUE(SameFile(dir / "soft.xyz", dir / "m.xyz"));
  EXPECT_TRUE(SameFile(dir / "sub" / ".." / "m.xyz", dir / "m.xyz"));
  EXPECT_FALSE(SameFile(dir / "m.xyz", dir / "sub"));
  EXPECT_TRUE(SameFile(dir / "sub" / ".." / "new.csv", dir / "new.csv"));  // neither exists
  EXPECT_FALSE(SameFile(dir / "new.csv", dir / "m.xyz"));
  EXPECT_TRUE(IsSameOrInside(dir / "sub", dir));
  EXPECT_TRUE(IsSameOrInside(dir, dir / "sub" / ".."));
  EXPECT_TRUE(IsSameOrInside(dir / "sub" / "new" / "x", dir / "sub"));
  EXPECT_FALSE(IsSameOrInside(dir, dir / "sub"));
  EXPECT_FALSE(IsSameOrInside(dir.string() + "x", dir));  // a prefix of the name is not inside
}

TEST(RefuseOutputsOverInputs, NamesBothPaths) {
  const fs::path dir = testing::ScratchDir();
  std::ofstream(dir / "deviations.csv") << "1 2 3";
  try {
    RefuseOutputsOverInputs({dir / "report.png", dir / "deviations.csv"},
                            {{dir / "d.step", "--design"}, {dir / "deviations.csv", "--measured"}});
    FAIL() << "not refused";
  } catch (const InvalidInputError& e) {
    EXPECT_EQ(std::string(e.what()),
              Str((dir / "deviations.csv").string(), " would replace the input --measured ",
                  (dir / "deviations.csv").string(), ": choose another output folder"));
  }
  EXPECT_NO_THROW(RefuseOutputsOverInputs({dir / "report.png"}, {{dir / "deviations.csv", "x"}}));
  EXPECT_EQ(Slurp(dir / "deviations.csv"), "1 2 3");
}

}  // namespace
}  // namespace lensqc
