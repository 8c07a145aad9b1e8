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
// issue 31): with the binary PLY alone, 1 002 693 and 10 017 789 points took 460 and 3 224 MiB in
// session 13's build (322 bytes a point between them); session 18's, 360 and 3 228 MiB. A fixed
// part (the program, the design, its tessellations, the renderer) and a part per point (the
// points, the deviation field, power, the report's maps, the per-point output), each rounded up:
// 500 and 3 423 MiB. deviations.csv's rows have been made as they are written since session 18
// (its table of doubles was 190 bytes a point): 16 blocks of 8 192 rows of text at a time, at
// most 64 MiB more, or 512 bytes a row where the rows are fewer (1 002 693 points: 388 MiB with
// the CSV, 354 without, in one run).
constexpr double kBaseMb = 175;
constexpr double kBytesPerPoint = 340;
constexpr double kCsvTextMb = 64;
constexpr double kCsvTextBytesPerRow = 512;

double CsvTextMb(size_t points) {
  return std::min(kCsvTextMb, static_cast<double>(points) * kCsvTextBytesPerRow / 1048576.0);
}

// The model: the fixed part, the part per point, and the CSV's text where it is written.
double ModelMb(size_t points, DeviationsFormat format) {
  const bool csv = DeviationsFilesFor(format, points).csv;
  return kBaseMb + (csv ? CsvTextMb(points) : 0.0) +
         static_cast<double>(points) * kBytesPerPoint / 1048576.0;
}

// Line ends as TextLines counts them ("\n", "\r\n" and a lone "\r"), over a file read in pieces
// (`previous_cr`: the piece before ended in a "\r").
size_t LineEndsIn(const char* data, size_t size, bool& previous_cr) {
  size_t ends = 0;
  for (size_t i = 0; i < size; ++i) {
    if (data[i] == '\n') ends += !previous_cr;  // a CRLF's "\n" was counted at its "\r"
    else if (data[i] == '\r') ++ends;
    previous_cr = data[i] == '\r';
  }
  return ends;
}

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
  bool previous_cr = false;
  while (in.read(buffer.data(), static_cast<std::streamsize>(buffer.size())) || in.gcount() > 0) {
    const size_t got = static_cast<size_t>(in.gcount());
    lines += LineEndsIn(buffer.data(), got, previous_cr);
    last = buffer[got - 1];
  }
  if (in.bad()) throw IoError(measured.string() + ": cannot read");
  return lines + (last != '\n' && last != '\r');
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
  e.estimate_mb = ModelMb(e.points, format);
  return e;
}

MemoryEstimate SampledCheckMemoryEstimate(const std::filesystem::path& measured,
                                          DeviationsFormat format) {
  std::ifstream in(measured, std::ios::binary);
  if (!in) throw IoError(measured.string() + ": cannot read");
  MemoryEstimate e;
  std::error_code ec;
  const auto size = std::filesystem::file_size(measured, ec);
  if (ec) throw IoError(measured.string() + ": cannot read its size");
  e.file_mb = static_cast<double>(size) / 1048576.0;
  if (IsPly(measured)) {
    e.points = CountPoints(measured, in);
  } else {
    std::vector<char> sample(1 << 20);
    in.read(sample.data(), static_cast<std::streamsize>(sample.size()));
    const size_t got = static_cast<size_t>(in.gcount());
    bool previous_cr = false;
    const size_t lines = LineEndsIn(sample.data(), got, previous_cr);
    e.points = got == 0 ? 0
                        : static_cast<size_t>(static_cast<double>(size) *
                                              static_cast<double>(std::max<size_t>(lines, 1)) /
                                              static_cast<double>(got));
  }
  e.estimate_mb = ModelMb(e.points, format);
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
