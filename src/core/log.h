// The one logging facade of lensqc. Everything goes to stderr; results go to stdout or files.
// Levels:
//   kError    something failed; the operation is abandoned.
//   kWarning  something is suspicious but the operation goes on (a unit mix-up, duplicates).
//   kInfo     progress a user wants by default (one line per stage); silenced by --quiet.
//   kDebug    figures for developers (per-iteration costs, timings); shown with --verbose.
#pragma once

#include <sstream>
#include <string>
#include <utility>

namespace lensqc {

enum class LogLevel { kError = 0, kWarning = 1, kInfo = 2, kDebug = 3 };

// Messages above this level are dropped. Thread-safe.
void SetLogLevel(LogLevel level);
LogLevel GetLogLevel();
bool LogEnabled(LogLevel level);

// Writes one line "lensqc: <level>: message" to stderr (whole lines, never interleaved).
void Log(LogLevel level, const std::string& message);

// Concatenates anything streamable: Str("read ", n, " points").
template <typename... Args>
std::string Str(Args&&... args) {
  std::ostringstream out;
  (out << ... << std::forward<Args>(args));
  return out.str();
}

template <typename... Args>
void LogError(Args&&... args) {
  Log(LogLevel::kError, Str(std::forward<Args>(args)...));
}
template <typename... Args>
void LogWarning(Args&&... args) {
  if (LogEnabled(LogLevel::kWarning)) Log(LogLevel::kWarning, Str(std::forward<Args>(args)...));
}
template <typename... Args>
void LogInfo(Args&&... args) {
  if (LogEnabled(LogLevel::kInfo)) Log(LogLevel::kInfo, Str(std::forward<Args>(args)...));
}
template <typename... Args>
void LogDebug(Args&&... args) {
  if (LogEnabled(LogLevel::kDebug)) Log(LogLevel::kDebug, Str(std::forward<Args>(args)...));
}

}  // namespace lensqc
