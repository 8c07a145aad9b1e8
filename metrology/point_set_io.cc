#include "metrology/point_set_io.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <exception>
#include <limits>
#include <thread>
#include <bit>
#include <charconv>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <string_view>
#include <system_error>
#include <unordered_map>

#include "core/errors.h"
#include "core/hash.h"
#include "core/text.h"
#include "core/statistics.h"
#include "core/input_file.h"
#include "core/log.h"
#include "core/text_lines.h"
#include "core/timer.h"
#include "core/atomic_file.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"
#include "metrology/ply_header.h"

namespace lensqc::metrology {
namespace {

namespace fs = std::filesystem;


std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r'))
    s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r'))
    s.remove_suffix(1);
  return s;
}

// Splits on runs of spaces and tabs.
void SplitWhitespace(std::string_view line, std::vector<std::string_view>* out) {
  out->clear();
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t' || line[i] == '\r')) ++i;
    size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t' && line[j] != '\r') ++j;
    if (j > i) out->push_back(line.substr(i, j - i));
    i = j;
  }
}

void SplitOn(std::string_view line, char sep, std::vector<std::string_view>* out) {
  out->clear();
  size_t start = 0;
  for (size_t i = 0; i <= line.size(); ++i) {
    if (i == line.size() || line[i] == sep) {
      std::string_view f = Trim(line.substr(start, i - start));
      if (f.size() >= 2 && f.front() == '"' && f.back() == '"') f = f.substr(1, f.size() - 2);
      out->push_back(f);
      start = i + 1;
    }
  }
}

// Parses one coordinate field; throws "path:line: ..." naming the field (1-based) if it is not a
// finite number. `decimal_comma` accepts "1,25" (semicolon-separated CSV from European locales).
double ParseField(
    std::string_view field, bool decimal_comma, const std::string& path, long line, int column) {
  std::string buffer;
  if (decimal_comma && field.find(',') != std::string_view::npos) {
    buffer.assign(field);
    std::replace(buffer.begin(), buffer.end(), ',', '.');
    field = buffer;
  }
  std::string_view digits = field;
  if (!digits.empty() && digits.front() == '+') digits.remove_prefix(1);
  double value = 0;
  const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
  if (digits.empty() || ec == std::errc::invalid_argument || ptr != digits.data() + digits.size())
    throw InvalidInputError(
        AtLine(path, line,
               Str("field ", column, " ('", Excerpt(std::string(field)), "') is not a number")));
  if (ec == std::errc::result_out_of_range || !std::isfinite(value))
    throw InvalidInputError(AtLine(
        path, line,
        Str("field ", column, " ('", Excerpt(std::string(field)), "') is not a finite number")));
  return value;
}

std::string ReadWholeFile(const fs::path& path, std::ifstream& in) {
  std::string data;
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) throw IoError(Str(path.string(), ": cannot read"));
  data.resize(static_cast<size_t>(size));
  in.seekg(0, std::ios::beg);
  in.read(data.data(), size);
  if (!in) throw IoError(Str(path.string(), ": read failed"));
  return data;
}

// Room for a point a line (CR, LF or CRLF ends one; a point's line has at least 6 bytes), so that
// a scanner's million points are not copied through every doubling of the arrays, nor left with
// up to twice their room.
void ReserveALinePerPoint(const std::string& data, PointSet* out) {
  const auto count = [&](char c) {
    return static_cast<size_t>(std::count(data.begin(), data.end(), c));
  };
  const size_t lf = count('\n');
  const size_t lines = std::min(1 + (lf > 0 ? lf : count('\r')), data.size() / 6 + 1);
  out->points.reserve(lines);
  out->source_lines.reserve(lines);
}

bool IsSkippable(std::string_view line) {
  const std::string_view t = Trim(line);
  return t.empty() || t.front() == '#';
}

// The line ends (as TextLines counts them: "\n", "\r\n", a lone "\r") in data[begin, end).
long LineEnds(std::string_view data, size_t begin, size_t end) {
  long n = static_cast<long>(std::count(data.begin() + static_cast<std::ptrdiff_t>(begin),
                                        data.begin() + static_cast<std::ptrdiff_t>(end), '\n'));
  for (size_t i = data.find('\r', begin); i < end; i = data.find('\r', i + 1))
    n += i + 1 >= data.size() || data[i + 1] != '\n';  // a lone "\r"
  return n;
}

// XYZ lines from `lines` to its end: the points, their line numbers, the lines read and skipped.
// `expected_columns` 0: the first data line fixes the layout (and is set); else every data line
// must have that many fields.
struct XyzPart {
  Vec3* points = nullptr;  // room for `room` points and their line numbers
  long* lines = nullptr;
  size_t room = 0, count = 0;
  long read = 0, skipped = 0;
};
void ParseXyzLines(TextLines& lines, const std::string& path, const PointSetReadOptions& options,
                   size_t& expected_columns, XyzPart& part, bool stop_after_first = false) {
  std::string_view line;
  std::vector<std::string_view> fields;
  const int needed = *std::max_element(options.xyz_columns.begin(), options.xyz_columns.end()) + 1;
  while (lines.Next(&line)) {
    ++part.read;
    if (IsSkippable(line)) {
      ++part.skipped;
      continue;
    }
    SplitWhitespace(line, &fields);
    if (expected_columns == 0) {
      // The first data line fixes the layout; a later line that differs is a corrupt record.
      if (fields.size() < 3 || static_cast<int>(fields.size()) < needed)
        throw InvalidInputError(AtLine(
            path, lines.number(),
            Str("expected at least ", std::max(3, needed), " columns, found ", fields.size())));
      expected_columns = fields.size();
    } else if (fields.size() != expected_columns) {
      throw InvalidInputError(AtLine(path, lines.number(),
                                     Str("expected ", expected_columns,
                                         " columns (as on the first "
                                         "data line), found ",
                                         fields.size())));
    }
    Vec3 p;
    for (int a = 0; a < 3; ++a) {
      const int c = options.xyz_columns[a];
      p[a] = ParseField(fields[c], false, path, lines.number(), c + 1);
    }
    if (part.count == part.room)  // the caller's bound (a point a line) is never passed
      throw InvalidInputError(AtLine(path, lines.number(), "more points than lines"));
    part.points[part.count] = p;
    part.lines[part.count++] = lines.number();
    if (stop_after_first) return;
  }
}

// The points of one window of an XYZ file: whole lines, numbered from `lines_before` + 1, from
// window[start, end) (start is 0 only at the file's start, where TextLines skips a BOM; a later
// window keeps the line end before it at [0, 1) and starts at 1). The first data line of the
// file fixes the layout (`expected_columns` 0 until then). A window of a scanner's size is parsed
// in pieces on all cores, cut after a "\n" (so never inside a CRLF), each numbering its lines from
// the line ends before it and writing its points into its own stretch of the arrays (room for a
// point a line); the stretches are then closed up in order, and the first bad line of the window
// is the one reported, as a sequential reading would. Returns the line ends in the window.
long ReadXyzWindow(std::string_view window, size_t start, long lines_before,
                   const std::string& path, const PointSetReadOptions& options,
                   size_t& expected_columns, PointSet* out, PointSetReport* report) {
  TextLines lines(window, start, lines_before);  // CR, LF and CRLF end lines
  if (expected_columns == 0) {  // up to the first point of the file
    Vec3 first_point;
    long first_line = 0;
    XyzPart head{&first_point, &first_line, 1};
    ParseXyzLines(lines, path, options, expected_columns, head, true);
    report->lines_read += head.read, report->lines_skipped += head.skipped;
    if (head.count) out->points.push_back(first_point), out->source_lines.push_back(first_line);
  }
  constexpr size_t kPieceBytes = size_t{4} << 20;
  const size_t from = std::min(lines.position(), window.size());
  const size_t threads = std::clamp<size_t>(std::thread::hardware_concurrency(), 1, 8);
  const size_t pieces = std::min(threads, (window.size() - from) / kPieceBytes + 1);
  std::vector<size_t> cut{from};
  for (size_t k = 1; k < pieces; ++k) {
    const size_t at = window.find('\n', std::max(cut.back(), from + (window.size() - from) * k / pieces));
    if (at == std::string_view::npos) break;
    cut.push_back(at + 1);
  }
  cut.push_back(window.size());
  std::vector<XyzPart> parts(cut.size() - 1);
  std::vector<long> ends(parts.size()), before(parts.size(), lines.number());
  const ParallelOptions each{.min_items_per_thread = 1, .chunk = 1};
  ParallelFor(parts.size(), [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) ends[k] = LineEnds(window, cut[k], cut[k + 1]);
  }, each);
  size_t room = 0;
  for (size_t k = 0; k < parts.size(); ++k) {
    if (k > 0) before[k] = before[k - 1] + ends[k - 1];
    parts[k].room = static_cast<size_t>(ends[k]) + 1;
    room += parts[k].room;
  }
  const size_t n0 = out->points.size();
  out->points.resize(n0 + room);
  out->source_lines.resize(n0 + room);
  for (size_t k = 0, at = n0; k < parts.size(); at += parts[k++].room)
    parts[k].points = &out->points[at], parts[k].lines = &out->source_lines[at];
  std::vector<std::exception_ptr> failed(parts.size());
  ParallelFor(parts.size(), [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) {
      try {
        TextLines piece(window.substr(0, cut[k + 1]), cut[k], before[k]);
        size_t columns = expected_columns;
        ParseXyzLines(piece, path, options, columns, parts[k]);
      } catch (...) {
        failed[k] = std::current_exception();
      }
    }
  }, each);
  for (const std::exception_ptr& e : failed)
    if (e) std::rethrow_exception(e);
  size_t n = n0;
  for (const XyzPart& part : parts) {
    report->lines_read += part.read, report->lines_skipped += part.skipped;
    if (part.points != &out->points[n]) {  // a stretch moves down, never onto a later one
      std::copy_n(part.points, part.count, out->points.begin() + static_cast<std::ptrdiff_t>(n));
      std::copy_n(part.lines, part.count, out->source_lines.begin() + static_cast<std::ptrdiff_t>(n));
    }
    n += part.count;
  }
  out->points.resize(n);
  out->source_lines.resize(n);
  long line_ends = LineEnds(window, start, from);
  for (const long e : ends) line_ends += e;
  return line_ends;
}

// An XYZ file read as a stream of windows of options.window_bytes (whole lines: a window ends after
// its last line end, the rest starts the next), so that a scanner's 10 million points are never
// held as text beside their numbers: one buffer, reused. Every byte goes to `on_bytes` in order
// (a hash of what was parsed). Returns the file's size in bytes.
size_t ReadXyzStream(std::ifstream& in, const std::string& path, const PointSetReadOptions& options,
                     size_t file_bytes, PointSet* out, PointSetReport* report) {
  const size_t window_bytes = options.window_bytes;
  // Room for a point a line from the file's size and its first window's bytes a line (a
  // reservation is address space: only what is written counts).
  std::vector<char> buffer(std::min(window_bytes, std::max<size_t>(file_bytes, 1)) + 1);
  size_t held = 0;           // bytes in the buffer: [0, keep) context, then unparsed ones
  size_t keep = 0;           // 1 after the first window: the line end before the unparsed bytes
  size_t total = 0;
  long lines_before = 0;
  size_t expected_columns = 0;
  bool reserved = false;
  for (bool end_of_file = false; !end_of_file;) {
    if (held == buffer.size()) buffer.resize(2 * buffer.size());  // a line longer than a window
    else if (total > 0 && buffer.size() < window_bytes + 1) buffer.resize(window_bytes + 1);  // grew
    in.read(buffer.data() + held, static_cast<std::streamsize>(buffer.size() - held));
    const size_t got = static_cast<size_t>(in.gcount());
    if (in.bad()) throw IoError(Str(path, ": read failed"));
    end_of_file = held + got < buffer.size();
    if (options.on_bytes && got > 0) options.on_bytes(std::string_view(buffer.data() + held, got));
    total += got;
    held += got;
    if (total > input_kind::kPoints.max_bytes)  // a file that grows while it is read
      throw InvalidInputError(Str(path, ": grew past the ", ByteCountText(input_kind::kPoints.max_bytes),
                                  " a point file may be while it was read"));
    std::string_view window(buffer.data(), held);
    size_t cut = held;  // at the end of the file, everything
    if (!end_of_file) {
      // After the last "\n"; failing that after a lone "\r" known not to start a CRLF.
      cut = window.rfind('\n');
      if (cut == std::string_view::npos || cut < keep) {
        cut = held >= 2 ? window.rfind('\r', held - 2) : std::string_view::npos;
        if (cut == std::string_view::npos || cut < keep) continue;  // no line ends: read on
      }
      ++cut;
    }
    if (!reserved && !end_of_file) {
      const long lines = std::max<long>(1, LineEnds(window, keep, cut));
      const double bytes_a_line = static_cast<double>(cut - keep) / static_cast<double>(lines);
      // At most a point a 6 bytes (a point's line has at least 6): blank lines first ask no more.
      const size_t guess = std::min(
          static_cast<size_t>(1.05 * static_cast<double>(file_bytes) / bytes_a_line) + 16,
          file_bytes / 6 + 16);
      out->points.reserve(guess);
      out->source_lines.reserve(guess);
    }
    reserved = true;
    lines_before += ReadXyzWindow(window.substr(0, cut), keep, lines_before, path, options,
                                  expected_columns, out, report);
    if (end_of_file) break;
    // The line end before the unparsed bytes stays as the next window's context.
    std::memmove(buffer.data(), buffer.data() + cut - 1, held - cut + 1);
    held = held - cut + 1;
    keep = 1;
  }
  return total;
}

void ReadCsv(const std::string& data,
             const std::string& path,
             const PointSetReadOptions& options,
             PointSet* out,
             PointSetReport* report) {
  TextLines lines(data);  // skips a UTF-8 BOM; CR, LF and CRLF end lines
  ReserveALinePerPoint(data, out);
  std::string_view line;
  std::vector<std::string_view> fields;
  // Header: the first line that is neither blank nor a '#' comment.
  bool have_header = false;
  while (lines.Next(&line)) {
    ++report->lines_read;
    if (IsSkippable(line)) {
      ++report->lines_skipped;
      continue;
    }
    have_header = true;
    break;
  }
  if (!have_header) throw InvalidInputError(AtLine(path, 0, "no CSV header line (file is empty)"));
  const long header_line = lines.number();
  const char sep = line.find(';') != std::string_view::npos ? ';' : ',';
  SplitOn(line, sep, &fields);
  const size_t num_columns = fields.size();
  std::array<size_t, 3> column{};
  std::string names;
  for (size_t i = 0; i < fields.size(); ++i) names += (i ? ", " : "") + std::string(fields[i]);
  // A column named twice (any case) would make "which x" depend on the order: an error.
  for (size_t i = 0; i < num_columns; ++i)
    for (size_t j = 0; j < i; ++j)
      if (!fields[i].empty() && AsciiLower(fields[i]) == AsciiLower(fields[j]))
        throw InvalidInputError(AtLine(path, header_line,
                                       Str("CSV column '", Excerpt(fields[i]), "' appears twice (",
                                           "columns ", j + 1, " and ", i + 1, ")")));
  for (int a = 0; a < 3; ++a) {
    const std::string want = AsciiLower(options.csv_columns[a]);
    size_t found = num_columns;
    for (size_t i = 0; i < num_columns; ++i)
      if (AsciiLower(fields[i]) == want) {
        found = i;
        break;
      }
    if (found == num_columns)
      throw InvalidInputError(AtLine(
          path, header_line,
          Str("CSV header has no column '", options.csv_columns[a], "' (columns: ", names, ")")));
    column[a] = found;
  }
  while (lines.Next(&line)) {
    ++report->lines_read;
    if (IsSkippable(line)) {
      ++report->lines_skipped;
      continue;
    }
    SplitOn(line, sep, &fields);
    if (fields.size() != num_columns)
      throw InvalidInputError(AtLine(
          path, lines.number(), Str("expected ", num_columns, " fields, found ", fields.size())));
    Vec3 p;
    for (int a = 0; a < 3; ++a)
      p[a] = ParseField(fields[column[a]], sep == ';', path, lines.number(),
                        static_cast<int>(column[a]) + 1);
    out->points.push_back(p);
    out->source_lines.push_back(lines.number());
  }
}

// ---- PLY (vertices only) ----

// The value of type T stored (in host byte order) at `bytes`, which need not be aligned.
template <typename T>
double Unaligned(const unsigned char* bytes) {
  T v;
  std::memcpy(&v, bytes, sizeof v);
  return static_cast<double>(v);
}

// Reads one binary scalar at `pos`, advancing it; false if the data ends first.
bool ReadBinary(std::string_view data, size_t* pos, PlyType type, bool swap, double* value) {
  const size_t size = PlySize(type);
  if (*pos + size > data.size()) return false;
  unsigned char bytes[8];
  std::memcpy(bytes, data.data() + *pos, size);
  if (swap) std::reverse(bytes, bytes + size);
  *pos += size;
  switch (type) {
    case PlyType::kInt8: *value = Unaligned<int8_t>(bytes); break;
    case PlyType::kUint8: *value = Unaligned<uint8_t>(bytes); break;
    case PlyType::kInt16: *value = Unaligned<int16_t>(bytes); break;
    case PlyType::kUint16: *value = Unaligned<uint16_t>(bytes); break;
    case PlyType::kInt32: *value = Unaligned<int32_t>(bytes); break;
    case PlyType::kUint32: *value = Unaligned<uint32_t>(bytes); break;
    case PlyType::kFloat32: *value = Unaligned<float>(bytes); break;
    case PlyType::kFloat64: *value = Unaligned<double>(bytes); break;
  }
  return true;
}

// Where x, y, z (and nx, ny, nz) are among the vertex element's properties.
struct VertexLayout {
  size_t element = 0;       // index of the vertex element
  std::array<int, 6> slot;  // property index of x y z nx ny nz, -1 if absent
  bool has_normals = false;
};

constexpr const char* kVertexNames[6] = {"x", "y", "z", "nx", "ny", "nz"};

VertexLayout FindVertexLayout(const PlyHeader& header, const std::string& path) {
  VertexLayout layout;
  layout.element = header.Find("vertex");
  if (layout.element == header.elements.size())
    throw InvalidInputError(AtLine(path, 0, "PLY file has no vertex element"));
  const PlyElement& vertex = header.elements[layout.element];
  layout.slot.fill(-1);
  for (size_t p = 0; p < vertex.properties.size(); ++p)
    for (int s = 0; s < 6; ++s)
      if (vertex.properties[p].name == kVertexNames[s] && !vertex.properties[p].is_list)
        layout.slot[s] = static_cast<int>(p);
  if (layout.slot[0] < 0 || layout.slot[1] < 0 || layout.slot[2] < 0)
    throw InvalidInputError(AtLine(path, 0, "PLY vertex element lacks x, y or z"));
  layout.has_normals = layout.slot[3] >= 0 && layout.slot[4] >= 0 && layout.slot[5] >= 0;
  return layout;
}

void AddVertex(const VertexLayout& layout, const std::vector<double>& values, long source,
               PointSet* out) {
  out->points.emplace_back(values[0], values[1], values[2]);
  out->source_lines.push_back(source);
  if (layout.has_normals) out->normals.emplace_back(values[3], values[4], values[5]);
}

// ASCII records: one per line; elements before the vertices are skipped line by line.
void ReadPlyAscii(const std::string& data, const PlyHeader& header, const VertexLayout& layout,
                  const std::string& path, PointSet* out, PointSetReport* report) {
  TextLines lines(data, header.data_offset, header.lines);
  std::string_view line;
  std::vector<std::string_view> words;
  std::vector<double> values;
  const PlyElement& vertex = header.elements[layout.element];
  for (size_t e = 0; e <= layout.element; ++e) {
    for (size_t r = 0; r < header.elements[e].count; ++r) {
      if (!lines.Next(&line))
        throw InvalidInputError(AtLine(path, lines.number(),
                                       Str("truncated: ", header.elements[e].name, " record ",
                                           r + 1, " of ", header.elements[e].count, " missing")));
      if (e != layout.element) continue;
      SplitWhitespace(line, &words);
      values.assign(6, 0.0);
      size_t w = 0;
      for (size_t p = 0; p < vertex.properties.size(); ++p) {
        if (w >= words.size())
          throw InvalidInputError(AtLine(path, lines.number(), "too few values in vertex record"));
        const double v = ParseField(words[w], false, path, lines.number(), static_cast<int>(w) + 1);
        if (vertex.properties[p].is_list) {
          w += 1 + static_cast<size_t>(std::max(0.0, v));
          continue;
        }
        for (int s = 0; s < 6; ++s)
          if (layout.slot[s] == static_cast<int>(p)) values[s] = v;
        ++w;
      }
      if (w != words.size())
        throw InvalidInputError(
            AtLine(path, lines.number(),
                   Str("expected ", w, " values in vertex record, found ", words.size())));
      AddVertex(layout, values, lines.number(), out);
    }
  }
  report->lines_read = lines.number();
}

// Binary records: every element before the vertices is skipped record by record (lists by their
// counts); a vertex is named by its 1-based record number, as binary records have no line.
void ReadPlyBinary(const std::string& data, const PlyHeader& header, const VertexLayout& layout,
                   const std::string& path, PointSet* out, PointSetReport* report) {
  const bool swap =
      (header.encoding == PlyEncoding::kBinaryBig) != (std::endian::native == std::endian::big);
  const std::string_view bytes(data);
  size_t pos = header.data_offset;
  std::vector<double> values;
  for (size_t e = 0; e <= layout.element; ++e) {
    const PlyElement& element = header.elements[e];
    for (size_t r = 0; r < element.count; ++r) {
      values.assign(6, 0.0);
      for (size_t p = 0; p < element.properties.size(); ++p) {
        const PlyProperty& prop = element.properties[p];
        double v = 0;
        bool ok = true;
        if (prop.is_list) {
          double count = 0;
          ok = ReadBinary(bytes, &pos, prop.count_type, swap, &count);
          const size_t skip = static_cast<size_t>(std::max(0.0, count)) * PlySize(prop.type);
          ok = ok && pos + skip <= bytes.size();
          if (ok) pos += skip;
        } else {
          ok = ReadBinary(bytes, &pos, prop.type, swap, &v);
        }
        if (!ok)
          throw InvalidInputError(AtLine(path, 0, Str("truncated: ", element.name, " record ",
                                                      r + 1, " of ", element.count, " incomplete")));
        if (e == layout.element)
          for (int s = 0; s < 6; ++s)
            if (layout.slot[s] == static_cast<int>(p)) values[s] = v;
      }
      if (e != layout.element) continue;
      const long record = static_cast<long>(r) + 1;
      for (int s = 0; s < (layout.has_normals ? 6 : 3); ++s)
        if (!std::isfinite(values[s]))
          throw InvalidInputError(AtLine(
              path, 0, Str("vertex record ", record, ": ", kVertexNames[s], " is not finite")));
      AddVertex(layout, values, record, out);
    }
  }
  report->lines_read = static_cast<long>(header.elements[layout.element].count);
}

// Normals are stored as read; a zero normal cannot be made unit length.
void NormaliseNormals(const std::string& path, bool ascii, PointSet* out) {
  for (size_t i = 0; i < out->normals.size(); ++i) {
    const double len = out->normals[i].norm();
    if (!(len > 0))
      throw InvalidInputError(AtLine(path, ascii ? out->source_lines[i] : 0,
                                     Str("vertex ", i + 1, " has a zero normal")));
    out->normals[i] /= len;
  }
}

void ReadPly(const std::string& data, const std::string& path, PointSet* out,
             PointSetReport* report) {
  const PlyHeader header = ParsePlyHeader(data, path);
  report->lines_read = header.lines;
  const VertexLayout layout = FindVertexLayout(header, path);
  // The header's count is the file's claim: every record takes at least one byte, so a file
  // cannot hold more records than it has bytes (a claim of 4e9 vertices must not allocate 100 GB).
  const size_t reserve = std::min<size_t>(header.elements[layout.element].count, data.size());
  out->points.reserve(reserve);
  out->source_lines.reserve(reserve);
  if (layout.has_normals) out->normals.reserve(reserve);
  const bool ascii = header.encoding == PlyEncoding::kAscii;
  if (ascii) ReadPlyAscii(data, header, layout, path, out, report);
  else ReadPlyBinary(data, header, layout, path, out, report);
  NormaliseNormals(path, ascii, out);
}

PointFormat FormatFromExtension(const fs::path& path) {
  const std::string ext = AsciiLower(path.extension().string());
  if (ext == ".xyz" || ext == ".txt" || ext == ".asc") return PointFormat::kXyz;
  if (ext == ".csv") return PointFormat::kCsv;
  if (ext == ".ply") return PointFormat::kPly;
  throw InvalidInputError(Str(path.string(), ": cannot tell the point format from extension '", ext,
                              "' (name it .xyz, .txt, .asc, .csv or .ply)"));
}

std::string FirstLines(const std::vector<long>& lines) {
  std::string s;
  for (size_t i = 0; i < lines.size() && i < 5; ++i)
    s += (i ? ", " : "") + std::to_string(lines[i]);
  if (lines.size() > 5) s += ", ...";
  return s;
}


// A grid cell, by its integer coordinates (held as doubles: they stay exact as long as they are
// below 2^53, and beyond that, coordinates 1 nm apart are equal doubles, in one cell).
struct Cell {
  double x, y, z;
  bool operator==(const Cell& o) const { return x == o.x && y == o.y && z == o.z; }
};

uint64_t HashOf(const Cell& c) {
  uint64_t b[3];
  std::memcpy(&b[0], &c.x, 8);
  std::memcpy(&b[1], &c.y, 8);
  std::memcpy(&b[2], &c.z, 8);
  return Fmix64(b[0] ^ Fmix64(b[1] ^ Fmix64(b[2])));
}

// The cells of the representatives, each to the head of its list of representatives: an
// open-addressing table of point indices (at most half full), a slot's cell recomputed from its
// point (a flat array: a node-based map's allocations and cache misses were a second of a
// million-point read).
template <class CellOf>  // Cell(uint32_t point)
class RepresentativeCells {
 public:
  RepresentativeCells(size_t n, CellOf cell_of) : cell_of_(std::move(cell_of)) {
    size_t capacity = 16;
    while (capacity < 2 * n) capacity *= 2;
    slots_.assign(capacity, kEmpty);
    mask_ = capacity - 1;
  }
  // The slot of cell c: holding a representative of c, or empty (where c would go).
  uint32_t& Slot(const Cell& c) {
    for (size_t slot = HashOf(c) & mask_;; slot = (slot + 1) & mask_)
      if (slots_[slot] == kEmpty || cell_of_(slots_[slot]) == c) return slots_[slot];
  }
  // Asks for cell c's first slot ahead of its Slot (the table outgrows the caches at millions).
  void Prefetch(const Cell& c) const { __builtin_prefetch(&slots_[HashOf(c) & mask_]); }
  static constexpr uint32_t kEmpty = UINT32_MAX;

 private:
  CellOf cell_of_;
  std::vector<uint32_t> slots_;
  size_t mask_ = 0;
};

// The points that repeat an earlier point (within `tolerance_mm`), in increasing order, each with
// the earlier point it repeats. Greedy in file order: a point that repeats none is a
// representative; a point within the tolerance of a representative repeats the earliest such
// one. Representatives are more than the tolerance apart, so a cell of 8 tolerances holds a
// bounded number of them, and a point looks only at the cells its tolerance ball touches (its
// own, and a neighbour along an axis where it lies within the tolerance of the cell's side: 2
// cells on average, not the 8 that cells of twice the tolerance would touch): linear in the
// points (expected, by hashing), whatever the number of copies of one position (a search of
// neighbours was quadratic in it).
// `candidates` (increasing; null: every point) limits the pass to the points that have another
// point within the tolerance: the others are representatives that nothing repeats, so leaving
// them out changes no answer (a point within the tolerance of a candidate is a candidate).
struct Duplicates {
  std::vector<uint32_t> index, of;  // point index[j] repeats the earlier point of[j]
  // Representatives that more than `max_copies` points repeat, and how many, in index order.
  std::vector<std::pair<uint32_t, uint32_t>> crowded;
};
Duplicates FindDuplicates(const std::vector<Vec3>& points, double tolerance_mm,
                          const std::vector<uint32_t>* candidates, size_t max_copies) {
  const size_t n = candidates ? candidates->size() : points.size();
  const auto at = [&](size_t j) -> uint32_t {
    return candidates ? (*candidates)[j] : static_cast<uint32_t>(j);
  };
  Duplicates out;
  std::vector<uint32_t> copies(n, 0);  // by a representative's place j among the candidates
  const double cell = 8 * tolerance_mm;
  constexpr double kReach = 0.125;  // the tolerance in cells
  const double tol2 = tolerance_mm * tolerance_mm;
  // The point's own cell; with `near`, the keys along each axis whose cells the ball touches
  // (count[a] of them, its own first).
  const auto key_of = [&](const Vec3& p, double* key, double (*near)[2], int* count) {
    for (int a = 0; a < 3; ++a) {
      if (cell > 0) {
        const double q = p(a) / cell;
        key[a] = std::floor(q) + 0.0;  // + 0.0: no -0 key
        if (!near) continue;
        near[a][0] = key[a];
        count[a] = 1;
        // The reach widened by the quotient's rounding (a few ulp of q, far from the origin).
        const double reach = kReach + 8 * std::numeric_limits<double>::epsilon() * std::abs(q);
        if (q - key[a] < reach) near[a][count[a]++] = key[a] - 1;
        else if (q - key[a] > 1 - reach) near[a][count[a]++] = key[a] + 1;
      } else {  // exact duplicates only: the coordinates are the cell
        key[a] = p(a) + 0.0;
        if (near) near[a][0] = key[a], count[a] = 1;
      }
    }
  };
  // Cells of the representatives (by their place j): the head of a list threaded through `next`.
  RepresentativeCells head(n, [&](uint32_t r) {
    double key[3];
    key_of(points[at(r)], key, nullptr, nullptr);
    return Cell{key[0], key[1], key[2]};
  });
  std::vector<uint32_t> next(n, UINT32_MAX);
  constexpr size_t kAhead = 16;  // points whose own cell's slot is asked for ahead
  for (size_t i = 0; i < n; ++i) {
    if (i + kAhead < n) {
      double ahead[3];
      key_of(points[at(i + kAhead)], ahead, nullptr, nullptr);
      head.Prefetch(Cell{ahead[0], ahead[1], ahead[2]});
    }
    const Vec3& p = points[at(i)];
    double key[3], near[3][2];
    int count[3];
    key_of(p, key, near, count);
    long found = -1;
    for (int x = 0; x < count[0]; ++x)
      for (int y = 0; y < count[1]; ++y)
        for (int z = 0; z < count[2]; ++z)
          for (uint32_t r = head.Slot(Cell{near[0][x], near[1][y], near[2][z]}); r != UINT32_MAX;
               r = next[r])
            if ((points[at(r)] - p).squaredNorm() <= tol2 && (found < 0 || r < found)) found = r;
    if (found >= 0) {
      out.index.push_back(at(i));
      out.of.push_back(at(static_cast<size_t>(found)));
      ++copies[static_cast<size_t>(found)];
      continue;
    }
    uint32_t& slot = head.Slot(Cell{key[0], key[1], key[2]});
    next[i] = slot;  // UINT32_MAX (the end of the list) for a cell's first representative
    slot = static_cast<uint32_t>(i);
  }
  for (size_t j = 0; j < n; ++j)
    if (copies[j] > max_copies) out.crowded.emplace_back(at(j), copies[j]);
  return out;
}

void Warn(PointSetReport* report, const std::string& message) {
  LogWarning(message);
  report->warnings.push_back(message);
}

}  // namespace

LengthUnit ParseLengthUnit(const std::string& text) {
  const std::string t = AsciiLower(text);
  if (t == "um" || t == "µm" || t == "micrometre" || t == "micron") return LengthUnit::kMicrometre;
  if (t == "mm") return LengthUnit::kMillimetre;
  if (t == "m") return LengthUnit::kMetre;
  throw InvalidInputError(Str("unknown length unit '", text, "' (use um, mm or m)"));
}

const char* UnitName(LengthUnit unit) {
  if (unit == LengthUnit::kMicrometre) return "um";
  return unit == LengthUnit::kMetre ? "m" : "mm";
}

double MillimetresPer(LengthUnit unit) {
  switch (unit) {
    case LengthUnit::kMicrometre:
      return 1e-3;
    case LengthUnit::kMillimetre:
      return 1.0;
    case LengthUnit::kMetre:
      return 1e3;
  }
  return 1.0;
}

std::string ToString(PointFormat format) {
  switch (format) {
    case PointFormat::kAuto:
      return "auto";
    case PointFormat::kXyz:
      return "xyz";
    case PointFormat::kCsv:
      return "csv";
    case PointFormat::kPly:
      return "ply";
  }
  return "?";
}

void PointSetReadOptions::Validate() const {
  for (int a = 0; a < 3; ++a)
    if (xyz_columns[a] < 0)
      throw InvalidInputError(
          Str("PointSetReadOptions.xyz_columns: column ", xyz_columns[a], " must be >= 0"));
  if (xyz_columns[0] == xyz_columns[1] || xyz_columns[0] == xyz_columns[2] ||
      xyz_columns[1] == xyz_columns[2])
    throw InvalidInputError("PointSetReadOptions.xyz_columns: x, y, z columns must differ");
  for (const std::string& name : csv_columns)
    if (name.empty()) throw InvalidInputError("PointSetReadOptions.csv_columns: empty name");
  if (min_points < 3)
    throw InvalidInputError(Str("PointSetReadOptions.min_points must be >= 3, got ", min_points));
  if (!(duplicate_tolerance_mm >= 0) || !std::isfinite(duplicate_tolerance_mm))
    throw InvalidInputError("PointSetReadOptions.duplicate_tolerance_mm must be >= 0");
  if (max_points_per_position < 2)
    throw InvalidInputError("PointSetReadOptions.max_points_per_position must be >= 2");
  if (window_bytes < 1)
    throw InvalidInputError("PointSetReadOptions.window_bytes must be >= 1");
  if (far_neighbour_k < 1)
    throw InvalidInputError("PointSetReadOptions.far_neighbour_k must be >= 1");
  if (!(far_factor > 1) || !std::isfinite(far_factor))
    throw InvalidInputError("PointSetReadOptions.far_factor must be > 1");
}

void CheckPointSet(const PointSet& set,
                   const PointSetReadOptions& options,
                   PointSetReport* report) {
  options.Validate();
  const size_t n = set.points.size();
  auto line_of = [&](size_t i) {
    return i < set.source_lines.size() ? set.source_lines[i] : static_cast<long>(i) + 1;
  };
  report->num_points = n;
  report->duplicate_indices.clear();
  report->duplicate_lines.clear();
  report->duplicate_of_lines.clear();
  report->far_indices.clear();
  report->far_lines.clear();
  report->nearest.reset();
  report->nearest_row = 0;
  const Vec3 extent = set.Bounds().Extent();
  report->extent_mm = extent.maxCoeff();
  report->unit_suspect =
      options.check_units && n > 0 && (report->extent_mm > 1000.0 || report->extent_mm < 1.0);
  if (report->unit_suspect)
    Warn(report, Str(set.source_path, ": extent ", report->extent_mm,
                     " mm, but a lens is 20-120 mm across: check the length unit (um, mm, m)"));
  if (n < 2) return;

  const double tol2 = options.duplicate_tolerance_mm * options.duplicate_tolerance_mm;
  const size_t max_copies = options.max_points_per_position - 1;
  Duplicates duplicates;
  const auto refuse_crowded = [&] {
    if (duplicates.crowded.empty()) return;
    const auto [r, copies] = duplicates.crowded.front();
    throw InvalidInputError(AtLine(
        set.source_path, line_of(r),
        Str(copies + size_t{1}, " of the ", n, " points lie at this line's position (within ",
            options.duplicate_tolerance_mm, " mm), more than the ",
            options.max_points_per_position,
            " one position may have: a stuck probe or a file written in a loop, not a "
            "measurement")));
  };
  const NeighborIndex index(set.points);
  // A k-d tree's search around thousands of copies of one position visits them all, for each of
  // them: its duplicates are found first, over every point, without the neighbour search. The
  // column grid is built only where its columns hold few points on average (bounded searches),
  // and its neighbour table then names the points to look at: those with another point within
  // the tolerance (a scan has next to none, so the duplicates pass is not a second hashing of
  // millions of points).
  if (!index.UsesColumnGrid()) {
    duplicates = FindDuplicates(set.points, options.duplicate_tolerance_mm, nullptr, max_copies);
    refuse_crowded();
  }
  const int k = options.far_neighbour_k;
  std::vector<double> nn(n, 0.0), kth(n, 0.0);
  // The k + 1 nearest for the far-point rule, at least 9 (kept in the report for a check's
  // local outliers: one search of a scanner's million points instead of two).
  const size_t row = std::min(n, static_cast<size_t>(std::max(k + 1, 9)));
  const size_t far = std::min(row, static_cast<size_t>(k + 1));
  auto nearest = std::make_shared<std::vector<uint32_t>>(n * row);
  std::vector<uint8_t> has_copy(n, 0);  // another point within the tolerance
  ParallelFor(n, [&](size_t begin, size_t end) {
    std::vector<double> d2(row);
    for (size_t i = begin; i < end; ++i) {
      index.NearestInto(set.points[i], static_cast<int>(row), &(*nearest)[i * row], d2.data());
      // The nearest point that is not a copy of this one (none among the k + 1: spacing unknown).
      size_t first_other = 0;
      while (first_other < far && d2[first_other] <= tol2) ++first_other;
      nn[i] = first_other < far ? std::sqrt(d2[first_other]) : 0.0;
      kth[i] = std::sqrt(d2[far - 1]);
      has_copy[i] = row > 1 && d2[1] <= tol2;  // the point itself and another
    }
  }, {.chunk = 4096});
  report->nearest = std::move(nearest);
  report->nearest_row = row;
  if (index.UsesColumnGrid()) {
    std::vector<uint32_t> candidates;
    for (size_t i = 0; i < n; ++i)
      if (has_copy[i]) candidates.push_back(static_cast<uint32_t>(i));
    duplicates =
        FindDuplicates(set.points, options.duplicate_tolerance_mm, &candidates, max_copies);
    refuse_crowded();
  }
  has_copy = {};
  std::vector<double> spacings;
  spacings.reserve(n);
  for (size_t i = 0; i < n; ++i)
    if (nn[i] > 0) spacings.push_back(nn[i]);
  for (size_t j = 0; j < duplicates.index.size(); ++j) {
    report->duplicate_indices.push_back(duplicates.index[j]);
    report->duplicate_lines.push_back(line_of(duplicates.index[j]));
    report->duplicate_of_lines.push_back(line_of(duplicates.of[j]));
  }
  report->median_spacing_mm = spacings.empty() ? 0.0 : Median(spacings);
  if (n > static_cast<size_t>(k)) {
    report->far_threshold_mm = options.far_factor * (kth.empty() ? 0.0 : Median(kth));
    for (size_t i = 0; i < n; ++i)
      if (report->far_threshold_mm > 0 && kth[i] > report->far_threshold_mm) {
        report->far_indices.push_back(i);
        report->far_lines.push_back(line_of(i));
      }
  }
  if (!report->duplicate_indices.empty())
    Warn(report, Str(set.source_path, ": ", report->duplicate_indices.size(),
                     " duplicate points (within ", options.duplicate_tolerance_mm,
                     " mm of an earlier point), lines ", FirstLines(report->duplicate_lines)));
  if (!report->far_indices.empty())
    Warn(report, Str(set.source_path, ": ", report->far_indices.size(),
                     " points far from the others (", k, "-th neighbour beyond ",
                     report->far_threshold_mm, " mm), lines ", FirstLines(report->far_lines)));
}

PointSet ReadPointSet(const fs::path& path,
                      const PointSetReadOptions& options,
                      PointSetReport* report_out) {
  options.Validate();
  const Timer timer;
  PointSetReport local;
  PointSetReport& report = report_out ? *report_out : local;
  report = PointSetReport();
  // A missing file, a folder or a pipe: said before its extension.
  std::ifstream in = OpenForReading(path, input_kind::kPoints);
  const PointFormat format =
      options.format == PointFormat::kAuto ? FormatFromExtension(path) : options.format;
  report.format = format;
  const std::string name = path.string();
  PointSet set;
  set.source_path = name;
  size_t bytes = 0;
  if (format == PointFormat::kXyz) {
    std::error_code ec;
    const std::uintmax_t size = fs::file_size(path, ec);
    bytes = ReadXyzStream(in, name, options, ec ? 0 : static_cast<size_t>(size), &set, &report);
  } else {
    const std::string data = ReadWholeFile(path, in);
    if (options.on_bytes && !data.empty()) options.on_bytes(data);
    bytes = data.size();
    if (format == PointFormat::kCsv) ReadCsv(data, name, options, &set, &report);
    if (format == PointFormat::kPly) ReadPly(data, name, &set, &report);
  }
  if (set.points.size() < options.min_points)
    throw InvalidInputError(AtLine(
        name, 0,
        set.points.empty() ? std::string(bytes == 0 ? "empty file: no points"
                                                    : "no points (only comments or blank lines)")
                           : Str("only ", set.points.size(), " points, at least ",
                                 options.min_points, " needed")));
  const double scale = MillimetresPer(options.unit);
  if (scale != 1.0)
    for (Vec3& p : set.points) p *= scale;
  CheckPointSet(set, options, &report);
  report.seconds = timer.Seconds();
  LogDebug(name, ": read ", set.size(), " points (", ToString(format), ") in ", report.seconds,
           " s");
  return set;
}

void WriteXyz(const PointSet& set, const fs::path& path, const std::string& comment,
              int significant_digits) {
  if (significant_digits < 6 || significant_digits > 17)
    throw InvalidInputError(Str(path.string(), ": significant_digits must be in 6..17"));
  WriteFileAtomically(path, [&](std::ostream& out) {
    out << "# lensqc point set, x y z in mm\n";
    if (!comment.empty()) {
      std::istringstream lines(comment);
      std::string line;
      while (std::getline(lines, line)) out << "# " << line << "\n";
    }
    char buffer[96];
    for (const Vec3& p : set.points) {
      const int len =
          std::snprintf(buffer, sizeof buffer, "%.*g %.*g %.*g\n", significant_digits, p.x(),
                        significant_digits, p.y(), significant_digits, p.z());
      out.write(buffer, len);
    }
  });
}

void RequireAreaCoverage(const std::filesystem::path& path, const std::vector<Vec3>& points,
                         size_t duplicates, size_t min_distinct) {
  const size_t distinct = points.size() - std::min(duplicates, points.size());
  if (distinct < min_distinct)
    throw InvalidInputError(Str(path.string(), ": only ", distinct, " distinct points of ",
                                points.size(), " (at least ", min_distinct, " needed)"));
  Vec3 mean = Vec3::Zero();
  for (const Vec3& p : points) mean += p;
  mean /= static_cast<double>(points.size());
  Mat3 cov = Mat3::Zero();
  for (const Vec3& p : points) cov += (p - mean) * (p - mean).transpose();
  cov /= static_cast<double>(points.size());
  const Vec3 ev = Eigen::SelfAdjointEigenSolver<Mat3>(cov, Eigen::EigenvaluesOnly).eigenvalues();
  const double along = std::sqrt(std::max(ev(2), 0.0)), across = std::sqrt(std::max(ev(1), 0.0));
  if (!(along > 1e-9))
    throw InvalidInputError(Str(path.string(), ": all ", points.size(),
                                " points are at one position"));
  if (!(across > 0.01 * along))
    throw InvalidInputError(Str(path.string(), ": the points lie along one line (spread ", along,
                                " mm along it, ", across,
                                " mm across, RMS): a lens measurement must cover an area"));
}

}  // namespace lensqc::metrology
