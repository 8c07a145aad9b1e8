// Output files are written whole or not at all: into a temporary file beside the target, flushed,
// then renamed over it. A crash or a full disk never leaves a half-written report behind; SIGINT
// and SIGTERM remove the temporaries in progress, and a later run removes those a killed process
// left.
#pragma once

#include <cstddef>
#include <filesystem>
#include <functional>
#include <ostream>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace lensqc {

// Calls `write` with a stream to a temporary file in the target's folder, then renames it to
// `path`. Throws IoError naming `path` if the folder is not writable, a write fails (disk full),
// or the rename fails; the temporary file is removed in every failure case.
void WriteFileAtomically(const std::filesystem::path& path,
                         const std::function<void(std::ostream&)>& write);
void WriteFileAtomically(const std::filesystem::path& path, std::string_view bytes);

// Creates `dir` (and parents) if needed; throws IoError if it exists as a file or cannot be made.
void EnsureDirectory(const std::filesystem::path& dir);

// A temporary file name beside `target` that this tool alone makes:
// "<folder>/.lensqc.tmp-<pid>-<n>-<target name>". While the object lives the name is in a
// registry that a SIGINT or SIGTERM handler empties (it unlinks the files, then ends the process
// with the signal's default action); the destructor removes the file unless Release() was called
// (the file was renamed away). The file itself is not created here. Move-only.
class TemporaryFile {
 public:
  explicit TemporaryFile(const std::filesystem::path& target);
  ~TemporaryFile();
  TemporaryFile(TemporaryFile&& other) noexcept;
  TemporaryFile& operator=(TemporaryFile&&) = delete;
  TemporaryFile(const TemporaryFile&) = delete;
  TemporaryFile& operator=(const TemporaryFile&) = delete;

  const std::filesystem::path& Path() const { return path_; }
  // The file is gone or renamed: neither the destructor nor a signal removes anything.
  void Release();

 private:
  std::filesystem::path path_;
  int slot_ = -1;  // registry slot, -1: none (registry full or released)
};

// Unlinks every temporary in the registry. Async-signal-safe: for the signal handler of a program
// that handles SIGINT or SIGTERM itself (the handler this file installs is only installed where
// the signal's action was the default one).
void RemoveRegisteredTemporaries() noexcept;

// Removes the temporaries that an ended process of this tool left in `dir` (not its subfolders):
// regular files named ".lensqc.tmp-<pid>-..." and the names of earlier versions
// (".tmp-<pid>-<name>", ".<name>.tmp-<pid>-<n>") whose process <pid> is no longer running.
// Returns how many were removed; never throws.
size_t RemoveStaleTemporaries(const std::filesystem::path& dir);

// Moves `path` aside (renamed to a temporary name, then unlinked), so that it vanishes from its
// folder in one step. Nothing happens if it is not a regular file. Throws IoError naming `path`.
void RemoveAtomically(const std::filesystem::path& path);

// fsync of a folder, so that renames in it survive a power cut. Best effort (never throws).
void SyncFolder(const std::filesystem::path& dir);

// True when `a` and `b` name the same file: the same inode where both exist (hard links and
// symbolic links included), else the same canonical parent folder and name.
bool SameFile(const std::filesystem::path& a, const std::filesystem::path& b);

// True when `path` is `dir` or lies inside it, comparing canonical paths (symbolic links
// resolved as far as they exist).
bool IsSameOrInside(const std::filesystem::path& path, const std::filesystem::path& dir);

// A file the user gave, with how it was given ("--measured", "the manifest's lens 'L1'").
struct NamedInput {
  std::filesystem::path path;
  std::string given_as;
};

// Throws InvalidInputError "OUTPUT would replace the input GIVEN_AS INPUT: choose another output
// folder" for the first output that is the same file as an input (SameFile).
void RefuseOutputsOverInputs(const std::vector<std::filesystem::path>& outputs,
                             const std::vector<NamedInput>& inputs);

}  // namespace lensqc
