#include "qc/check/memory_estimate.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "metrology/ply_header.h"

namespace lensqc::qc {
namespace {

// The model's constants, from peak RSS measured on the progressive sample (docs/performance.md,
// issue 31; session 13's build): with deviations.csv, 2 821, 40 253, 1 002 693 and 10 017 789
// points took 167, 190, 673 and 4 165 MiB; with the binary PLY alone, 1 002 693 and 10 017 789
// points took 460 and 3 224 MiB (322 bytes a point between them). A fixed part (the program, the
// design, its tessellations, the renderer) and a part per point (the points, the deviation
// field, power, the report's maps, the per-point output), each rounded up: the model gives 176,
// 195, 682 and 5 238 MiB with the CSV and 500 and 3 423 MiB without.
constexpr double kBaseMb = 175;
constexpr double kBytesPerPointWithCsv = 530;
constexpr double kBytesPerPoint = 340;

bool IsPly(const std::filesystem::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext == ".ply";
}

// A text file's count is a pass over it: `check` holds a file to the limit before it makes its
// outputs and RunCheck again, so the counts are kept per file (its path, size and time), the
// last kKeptCounts files' at most.
constexpr size_t kKeptCounts = 64;
struct CountKey {
  std::string path;
  std::uintmax_t bytes = 0;
  std::filesystem::file_time_type written;
  bool operator<(const CountKey& o) const {
    return std::tie(path, bytes, written) < std::tie(o.path, o.bytes, o.written);
  }
};

size_t CountPoints(const std::filesystem::path& measured, std::ifstream& in) {
  std::vector<char> buffer(1 << 20);
  if (IsPly(measured)) {
    // The header is at the start; 64 KiB holds any header lensqc reads.
    in.read(buffer.data(), 65536);
    const metrology::PlyHeader h = metrology::ParsePlyHeader(
        std::string_view(buffer.data(), static_cast<size_t>(in.gcount())), measured.string());
    const size_t v = h.Find("vertex");
    return v < h.elements.size() ? h.elements[v].count : 0;
  }
  size_t lines = 0;
  char last = '\n';
  while (in.read(buffer.data(), static_cast<std::streamsize>(buffer.size())) || in.gcount() > 0) {
    const size_t got = static_cast<size_t>(in.gcount());
    lines += static_cast<size_t>(std::count(buffer.data(), buffer.data() + got, '\n'));
    last = buffer[got - 1];
  }
  if (in.bad()) throw IoError(measured.string() + ": cannot read");
  return lines + (last != '\n');
}

}  // namespace

MemoryEstimate EstimateCheckMemory(const std::filesystem::path& measured, DeviationsFormat format) {
  std::ifstream in(measured, std::ios::binary);
  if (!in) throw IoError(measured.string() + ": cannot read");
  MemoryEstimate e;
  std::error_code size_ec, path_ec, time_ec;
  const auto size = std::filesystem::file_size(measured, size_ec);
  e.file_mb = size_ec ? 0.0 : static_cast<double>(size) / 1048576.0;
  CountKey key;
  key.path = std::filesystem::absolute(measured, path_ec).string();
  key.bytes = size;
  key.written = std::filesystem::last_write_time(measured, time_ec);
  const bool keyed = !size_ec && !path_ec && !time_ec;
  static std::mutex mutex;
  static std::map<CountKey, size_t> counted;
  std::optional<size_t> known;
  if (keyed) {
    const std::lock_guard<std::mutex> lock(mutex);
    if (const auto it = counted.find(key); it != counted.end()) known = it->second;
  }
  e.points = known ? *known : CountPoints(measured, in);
  if (keyed && !known) {
    const std::lock_guard<std::mutex> lock(mutex);
    if (counted.size() >= kKeptCounts) counted.clear();  // a watcher's stream of new files
    counted[key] = e.points;
  }
  const bool csv = DeviationsFilesFor(format, e.points).csv;
  e.estimate_mb = kBaseMb + static_cast<double>(e.points) *
                                (csv ? kBytesPerPointWithCsv : kBytesPerPoint) / 1048576.0;
  return e;
}

void RequireMemoryWithin(const std::filesystem::path& measured, double limit_mb,
                         DeviationsFormat format) {
  if (!(limit_mb > 0)) return;
  const MemoryEstimate e = EstimateCheckMemory(measured, format);
  if (e.estimate_mb > limit_mb)
    throw InvalidInputError(Str(measured.string(), ": a check of ", e.points, " points needs about ",
                                static_cast<long>(std::ceil(e.estimate_mb)), " MB, more than --max-memory-mb ",
                                static_cast<long>(limit_mb)));
}

}  // namespace lensqc::qc
