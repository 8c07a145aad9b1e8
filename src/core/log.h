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
#include <vector>

namespace lensqc {

enum class LogLevel { kError = 0, kWarning = 1, kInfo = 2, kDebug = 3 };

// Messages above this level are dropped. Thread-safe.
void SetLogLevel(LogLevel level);
LogLevel GetLogLevel();
bool LogEnabled(LogLevel level);

// Writes one line "lensqc: <level>: message" to stderr (whole lines, never interleaved).
void Log(LogLevel level, const std::string& message);

// While one lives, the lines logged on its thread are kept in it instead of written: for work done
// ahead on another thread whose messages belong to a later moment (a check's EGL context is made
// while its design is read; what the context says is news only once the design has been read).
// Replay writes them, from any thread, in order; lines never replayed are dropped. The innermost
// of nested holds keeps the lines.
class LogHold {
 public:
  struct Line {
    LogLevel level;
    std::string message;
  };
  LogHold();
  ~LogHold();
  LogHold(const LogHold&) = delete;
  LogHold& operator=(const LogHold&) = delete;
  // The lines kept so far, handed over (the hold keeps the ones that follow).
  std::vector<Line> Take();
  static void Replay(const std::vector<Line>& lines);

 private:
  friend void Log(LogLevel level, const std::string& message);
  std::vector<Line> lines_;
  LogHold* outer_;
};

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
