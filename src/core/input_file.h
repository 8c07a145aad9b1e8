// Opening a file that lensqc reads, with the errors a user needs: the path and what is wrong with
// it, the same words from every reader (designs, measurements, meshes, JSON, hashes).
#pragma once
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include "core/errors.h"

namespace lensqc {

// The file opened for binary reading. Throws IoError "PATH: no such file", "PATH: is a folder, not
// a file" or "PATH: cannot be opened: <reason>".
inline std::ifstream OpenForReading(const std::filesystem::path& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw IoError(path.string() + ": no such file");
  if (std::filesystem::is_directory(path, ec))
    throw IoError(path.string() + ": is a folder, not a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path.string() + ": cannot be opened: " + std::strerror(errno));
  return in;
}

}  // namespace lensqc
