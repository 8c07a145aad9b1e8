// A progress line on stderr for long runs (issue 31): the stage, the points read and the time
// elapsed, once a run has taken longer than a threshold (2 s), then every second. Only while a
// ProgressLine is alive; stdout, which may be machine-readable, is never written.
#pragma once

#include <cstddef>

namespace lensqc {

// Names the stage now running (a string with static storage, e.g. a literal) and, when not 0,
// the points read so far. Cheap and thread-safe; nothing happens without a ProgressLine.
void ProgressStage(const char* stage, size_t points = 0);

// While alive (one at a time), a thread prints "lensqc: STAGE, N points, T s" to stderr every
// `every_s` once `after_s` have passed: one line each when stderr is not a terminal, one line
// rewritten in place (ended when the object goes) when it is.
class ProgressLine {
 public:
  explicit ProgressLine(double after_s = 2.0, double every_s = 1.0);
  ~ProgressLine();
  ProgressLine(const ProgressLine&) = delete;
  ProgressLine& operator=(const ProgressLine&) = delete;

 private:
  bool owner_ = false;  // false for one made while another was alive
};

// Whether stderr is a terminal (the default for a progress line).
bool StderrIsTerminal();

}  // namespace lensqc
