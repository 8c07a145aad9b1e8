// Opening a file that lensqc reads, with the errors a user needs: the path and what is wrong with
// it, the same words from every reader (designs, measurements, meshes, JSON, hashes).
#pragma once
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include "core/errors.h"

namespace lensqc {

// One kind of input file: what a message calls it and the largest file of it that is read. A
// larger file is refused before a byte is read (a hostile file cannot exhaust the memory, and a
// reader never quotes a 200 MB field from it).
struct InputKind {
  const char* what = "input file";        // "point file", "tolerance file"
  std::uintmax_t max_bytes = 4ull << 30;  // larger files are refused
};

// The kinds lensqc reads. A point file of 4 GiB is about 100 million points (some 47 GB of
// memory in a check); the settings files are a few hundred bytes (1 MiB is thousands of times
// that); a check's result.json (--options, a batch's lens results) is tens of kilobytes.
namespace input_kind {
inline constexpr InputKind kAny{"input file", 4ull << 30};
inline constexpr InputKind kPoints{"point file", 4ull << 30};
inline constexpr InputKind kDesign{"design file", 2ull << 30};
inline constexpr InputKind kSagGrid{"sag grid file", 1ull << 30};
inline constexpr InputKind kJson{"JSON file", 64ull << 20};
inline constexpr InputKind kOptions{"options file", 64ull << 20};
inline constexpr InputKind kTolerances{"tolerance file", 1ull << 20};
inline constexpr InputKind kFixture{"fixture file", 1ull << 20};
inline constexpr InputKind kReferencePoints{"reference-point file", 1ull << 20};
}  // namespace input_kind

// "1 MiB", "64 MiB", "4 GiB" for a limit; plain bytes below 1 KiB.
inline std::string ByteCountText(std::uintmax_t bytes) {
  const char* units[] = {"bytes", "KiB", "MiB", "GiB", "TiB"};
  int u = 0;
  std::uintmax_t whole = bytes;
  while (u < 4 && whole >= 1024 && whole % 1024 == 0) whole /= 1024, ++u;
  return std::to_string(whole) + " " + units[u];
}

// The size in bytes of the regular file `path`. Throws IoError "PATH: no such file", "PATH: is a
// folder, not a file", "PATH: is not a regular file (a named pipe, a device or a socket)" (such a
// file can block a reader forever, or never end) or "PATH: N bytes, more than the M a KIND may
// be". Symbolic links are followed.
inline std::uintmax_t RequireInputFile(const std::filesystem::path& path,
                                       const InputKind& kind = input_kind::kAny) {
  std::error_code ec;
  const std::filesystem::file_status st = std::filesystem::status(path, ec);
  if (!std::filesystem::exists(st)) throw IoError(path.string() + ": no such file");
  if (std::filesystem::is_directory(st)) throw IoError(path.string() + ": is a folder, not a file");
  if (!std::filesystem::is_regular_file(st))
    throw IoError(path.string() +
                  ": is not a regular file (a named pipe, a device or a socket); lensqc reads "
                  "only files");
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) throw IoError(path.string() + ": cannot be read: " + ec.message());
  if (size > kind.max_bytes)
    throw IoError(path.string() + ": " + std::to_string(size) + " bytes, more than the " +
                  ByteCountText(kind.max_bytes) + " a " + kind.what + " may be");
  return size;
}

// The file opened for binary reading, after RequireInputFile's checks. Throws IoError as
// RequireInputFile does, or "PATH: cannot be opened: <reason>".
inline std::ifstream OpenForReading(const std::filesystem::path& path,
                                    const InputKind& kind = input_kind::kAny) {
  RequireInputFile(path, kind);
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path.string() + ": cannot be opened: " + std::strerror(errno));
  return in;
}

}  // namespace lensqc
