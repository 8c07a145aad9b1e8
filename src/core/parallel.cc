#include "core/parallel.h"

#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace lensqc {

void ParallelFor(size_t n, const std::function<void(size_t, size_t)>& body,
                 const ParallelOptions& options) {
  if (n == 0) return;
  const size_t hardware = std::max(1u, std::thread::hardware_concurrency());
  const size_t wanted = options.max_threads > 0 ? options.max_threads : hardware;
  const size_t by_work = std::max<size_t>(1, n / std::max<size_t>(1, options.min_items_per_thread));
  const size_t threads = std::min(wanted, by_work);
  const size_t chunk = options.chunk > 0 ? options.chunk : (n + threads - 1) / threads;
  const size_t chunks = (n + chunk - 1) / chunk;
  if (threads <= 1) {
    for (size_t c = 0; c < chunks; ++c) body(c * chunk, std::min(n, (c + 1) * chunk));
    return;
  }
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr first_error;
  std::mutex mutex;
  auto worker = [&] {
    for (size_t c = next++; c < chunks && !failed; c = next++) {
      try {
        body(c * chunk, std::min(n, (c + 1) * chunk));
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!first_error) first_error = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(threads - 1);
  for (size_t t = 1; t < std::min(threads, chunks); ++t) pool.emplace_back(worker);
  worker();
  for (std::thread& t : pool) t.join();
  if (first_error) std::rethrow_exception(first_error);
}

}  // namespace lensqc
