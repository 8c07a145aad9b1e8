#include "core/progress.h"

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <mutex>
#include <thread>

namespace lensqc {
namespace {

std::atomic<const char*> g_stage{"starting"};
std::atomic<size_t> g_points{0};

struct Ticker {
  std::mutex mutex;
  std::condition_variable wake;
  bool stop = false;
  bool printed = false;
  std::thread thread;
};
Ticker* g_ticker = nullptr;

}  // namespace

void ProgressStage(const char* stage, size_t points) {
  g_stage.store(stage, std::memory_order_relaxed);
  if (points) g_points.store(points, std::memory_order_relaxed);
}

bool StderrIsTerminal() { return isatty(STDERR_FILENO) == 1; }

ProgressLine::ProgressLine(double after_s, double every_s) {
  if (g_ticker) return;  // one at a time: an inner one adds nothing
  owner_ = true;
  g_ticker = new Ticker;
  const bool terminal = StderrIsTerminal();
  g_ticker->thread = std::thread([after_s, every_s, terminal, t = g_ticker] {
    const auto start = std::chrono::steady_clock::now();
    std::unique_lock lock(t->mutex);
    auto next = start + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                            std::chrono::duration<double>(after_s));
    while (!t->wake.wait_until(lock, next, [t] { return t->stop; })) {
      const double elapsed =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      const size_t points = g_points.load(std::memory_order_relaxed);
      char line[256];
      if (points)
        std::snprintf(line, sizeof line, "lensqc: %s, %zu points read, %.1f s", g_stage.load(), points,
                      elapsed);
      else
        std::snprintf(line, sizeof line, "lensqc: %s, %.1f s", g_stage.load(), elapsed);
      std::fprintf(stderr, terminal ? "\r%s\x1b[K" : "%s\n", line);
      std::fflush(stderr);
      t->printed = true;
      next += std::chrono::duration_cast<std::chrono::steady_clock::duration>(
          std::chrono::duration<double>(every_s));
    }
    if (terminal && t->printed) std::fputc('\n', stderr);
  });
}

ProgressLine::~ProgressLine() {
  Ticker* t = g_ticker;
  if (!owner_ || !t) return;
  {
    std::lock_guard lock(t->mutex);
    t->stop = true;
  }
  t->wake.notify_all();
  t->thread.join();
  delete t;
  g_ticker = nullptr;
}

}  // namespace lensqc
