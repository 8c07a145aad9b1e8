#include "core/clock.h"

#include <ctime>

namespace lensqc {

std::string IsoUtc(std::chrono::system_clock::time_point time) {
  const std::time_t t = std::chrono::system_clock::to_time_t(time);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string UtcNowIso() { return IsoUtc(std::chrono::system_clock::now()); }

}  // namespace lensqc
