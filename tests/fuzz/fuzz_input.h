// Shared by the libFuzzer harnesses: lensqc's readers take paths (they name the file in every
// error), so each input is written to a scratch file first; and only lensqc's own exceptions
// (InvalidInputError, IoError: a clear message for bad input) count as a clean outcome. Anything
// else escaping (std::out_of_range, a JSON library error, a crash, a hang) is a finding.
#pragma once
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::fuzz {

// One scratch file per process and extension, overwritten by every input: in /dev/shm where there
// is one (no disk writes at thousands of inputs a second), else the temporary folder. The folder
// is removed when the process exits.
inline std::filesystem::path WriteInput(const uint8_t* data, size_t size, const std::string& ext) {
  struct Folder {
    std::filesystem::path path;
    Folder() {
      std::error_code ec;
      const std::filesystem::path base = std::filesystem::is_directory("/dev/shm", ec)
                                             ? std::filesystem::path("/dev/shm")
                                             : std::filesystem::temp_directory_path();
      path = base / ("lensqc-fuzz-" + std::to_string(::getpid()));
      std::filesystem::create_directories(path);
    }
    ~Folder() {
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    }
  };
  static const Folder folder;
  const std::filesystem::path& dir = folder.path;
  const std::filesystem::path path = dir / ("input" + ext);
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
  return path;
}

// Quiet logs: warnings for suspicious content are expected on every other input.
inline void QuietLogs() {
  static const bool once = [] {
    SetLogLevel(LogLevel::kError);
    return true;
  }();
  (void)once;
}

// Runs `read`; lensqc's errors are the expected answer to bad bytes and are swallowed, after
// checking that they carry a message.
template <typename F>
void ExpectCleanOutcome(F&& read) {
  QuietLogs();
  try {
    read();
  } catch (const Error& e) {
    if (std::string(e.what()).empty()) __builtin_trap();  // an error must say what is wrong
  }
}

}  // namespace lensqc::fuzz
