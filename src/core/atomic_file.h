// Output files are written whole or not at all: into a temporary file beside the target, flushed,
// then renamed over it. A crash or a full disk never leaves a half-written report behind.
#pragma once

#include <filesystem>
#include <functional>
#include <ostream>
#include <string_view>

namespace lensqc {

// Calls `write` with a stream to a temporary file in the target's folder, then renames it to
// `path`. Throws IoError naming `path` if the folder is not writable, a write fails (disk full),
// or the rename fails; the temporary file is removed in every failure case.
void WriteFileAtomically(const std::filesystem::path& path,
                         const std::function<void(std::ostream&)>& write);
void WriteFileAtomically(const std::filesystem::path& path, std::string_view bytes);

// Creates `dir` (and parents) if needed; throws IoError if it exists as a file or cannot be made.
void EnsureDirectory(const std::filesystem::path& dir);

}  // namespace lensqc
