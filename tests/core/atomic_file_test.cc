#include "core/atomic_file.h"

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "core/errors.h"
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

}  // namespace
}  // namespace lensqc
