#include "metrology/range_grid_ply.h"

#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <vector>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"
#include "core/statistics.h"
#include "core/text_lines.h"
#include "core/timer.h"
#include "metrology/ply_header.h"

namespace lensqc::metrology {
namespace {

struct Header {
  bool ascii = false;
  bool has_range_grid = false;
  int num_cols = -1;
  int num_rows = -1;
  long num_vertices = -1;
  long num_grid = -1;
  int vertex_properties = 0;               // scalar properties per vertex record
  std::array<int, 3> xyz = {-1, -1, -1};   // their positions among the vertex properties
  std::vector<std::string> element_order;  // "vertex", "range_grid", others (must be empty)
  long lines = 0;                          // header lines, end_header included
  size_t data_offset = 0;                  // byte offset of the first record
};

// The range-grid view of the shared PLY header: grid size from obj_info, vertex and grid counts,
// where x, y, z are among the (scalar) vertex properties.
Header FromPlyHeader(const PlyHeader& ply, const std::string& path) {
  Header h;
  h.ascii = ply.encoding == PlyEncoding::kAscii;
  h.lines = ply.lines;
  h.data_offset = ply.data_offset;
  for (const auto& [name, value] : ply.obj_info) {
    if (name != "num_cols" && name != "num_rows") continue;
    long v = 0;
    const auto [end, ec] = std::from_chars(value.data(), value.data() + value.size(), v);
    if (ec != std::errc() || end != value.data() + value.size() || v <= 0 || v > 1000000)
      throw InvalidInputError(AtLine(path, h.lines, "bad " + name + " value"));
    (name == "num_cols" ? h.num_cols : h.num_rows) = static_cast<int>(v);
  }
  for (const PlyElement& e : ply.elements) {
    h.element_order.push_back(e.name);
    if (e.name == "range_grid") h.num_grid = long(e.count), h.has_range_grid = true;
    if (e.name != "vertex") continue;
    h.num_vertices = long(e.count);
    for (const PlyProperty& p : e.properties) {
      if (p.is_list)
        throw InvalidInputError(AtLine(path, h.lines, "list property in the vertex element"));
      for (int k = 0; k < 3; ++k)
        if (p.name == std::string(1, char('x' + k))) h.xyz[k] = h.vertex_properties;
      ++h.vertex_properties;
    }
  }
  return h;
}

// The header lines of a PLY file (up to end_header), read without the body.
std::string ReadHeaderText(std::istream& in) {
  std::string text, line;
  while (text.size() < (1u << 20) && std::getline(in, line)) {
    text += line + "\n";
    if (line.rfind("end_header", 0) == 0) break;
  }
  return text;
}

// Parses the whitespace-separated numbers of one line into `out`; false on a bad token.
bool ParseNumbers(std::string_view line, std::vector<double>& out) {
  out.clear();
  size_t i = 0;
  while (true) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    if (i == line.size()) return true;
    size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
    std::string_view word = line.substr(i, j - i);
    if (word.front() == '+') word.remove_prefix(1);
    // Decimal only (from_chars reads no hex); inf and nan are not coordinates.
    double v = 0;
    const auto [end, ec] = std::from_chars(word.data(), word.data() + word.size(), v);
    if (ec != std::errc() || end != word.data() + word.size() || !std::isfinite(v)) return false;
    out.push_back(v);
    i = j;
  }
}

}  // namespace

void RangeGridOptions::Validate() const {
  if (!(max_edge_factor > 1.0) || !std::isfinite(max_edge_factor))
    throw InvalidInputError(Str("RangeGridOptions.max_edge_factor = ", max_edge_factor,
                                " (must be a finite number > 1)"));
  if (!towards_scanner.allFinite() || towards_scanner.norm() == 0)
    throw InvalidInputError("RangeGridOptions.towards_scanner must be a finite non-zero vector");
}

bool IsRangeGridPly(const std::filesystem::path& path) {
  std::ifstream in = OpenForReading(path);
  try {
    const std::string text = ReadHeaderText(in);
    return FromPlyHeader(ParsePlyHeader(text, path.string()), path.string()).has_range_grid;
  } catch (const InvalidInputError&) {
    return false;
  }
}

Mesh ReadRangeGridPly(const std::filesystem::path& path,
                      const RangeGridOptions& options,
                      RangeGridReport* report) {
  options.Validate();
  const Timer timer;
  const std::string name = path.string();
  std::ifstream in = OpenForReading(path);
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw IoError(name + ": read error");
  const Header h = FromPlyHeader(ParsePlyHeader(data, name), name);
  if (!h.ascii)
    throw InvalidInputError(AtLine(name, 2, "only ASCII range-grid PLY files are supported"));
  if (!h.has_range_grid) throw InvalidInputError(AtLine(name, h.lines, "no range_grid element"));
  if (h.num_cols < 0 || h.num_rows < 0)
    throw InvalidInputError(AtLine(name, h.lines, "obj_info num_cols / num_rows missing"));
  if (h.num_grid != long(h.num_cols) * h.num_rows)
    throw InvalidInputError(
        AtLine(name, h.lines,
               Str("range_grid has ", h.num_grid,
                   " cells, num_cols x num_rows = ", long(h.num_cols) * h.num_rows)));
  if (h.num_vertices < 0) throw InvalidInputError(AtLine(name, h.lines, "no vertex element"));
  if (h.xyz[0] < 0 || h.xyz[1] < 0 || h.xyz[2] < 0)
    throw InvalidInputError(AtLine(name, h.lines, "vertex element lacks x, y or z"));
  for (const std::string& e : h.element_order)
    if (e != "vertex" && e != "range_grid")
      throw InvalidInputError(AtLine(name, h.lines, "unexpected element '" + e + "'"));

  Mesh mesh;
  // Counts are the header's claim; a file cannot hold more records than it has bytes.
  const size_t cap = data.size();
  mesh.vertices.reserve(std::min(size_t(h.num_vertices), cap));
  std::vector<int64_t> grid;
  grid.reserve(std::min(size_t(h.num_grid), cap));
  std::vector<double> numbers;
  TextLines lines(data, h.data_offset, h.lines);  // CR, LF and CRLF end lines
  long line_no = h.lines;
  auto next_line = [&](const char* what) {
    std::string_view line;
    if (!lines.Next(&line))
      throw InvalidInputError(
          AtLine(name, line_no, Str("file ends before all ", what, " records")));
    line_no = lines.number();
    if (!ParseNumbers(line, numbers))
      throw InvalidInputError(AtLine(name, line_no, "bad number"));
  };
  for (const std::string& element : h.element_order) {
    if (element == "vertex") {
      for (long i = 0; i < h.num_vertices; ++i) {
        next_line("vertex");
        if (long(numbers.size()) != h.vertex_properties)
          throw InvalidInputError(AtLine(
              name, line_no,
              Str("expected ", h.vertex_properties, " vertex values, got ", numbers.size())));
        mesh.vertices.emplace_back(numbers[h.xyz[0]], numbers[h.xyz[1]], numbers[h.xyz[2]]);
      }
    } else {
      for (long i = 0; i < h.num_grid; ++i) {
        next_line("range_grid");
        if (numbers.empty() || numbers[0] != std::floor(numbers[0]) ||
            long(numbers.size()) != 1 + long(numbers[0]))
          throw InvalidInputError(AtLine(name, line_no, "bad range_grid list"));
        if (numbers[0] == 0) {
          grid.push_back(-1);
          continue;
        }
        // Cells with several samples (rare) keep the first: one surface point per grid cell.
        const double index = numbers[1];
        if (index < 0 || index >= double(h.num_vertices) || index != std::floor(index))
          throw InvalidInputError(
              AtLine(name, line_no, Str("vertex index ", index, " out of range")));
        grid.push_back(int64_t(index));
      }
    }
  }

  const int cols = h.num_cols, rows = h.num_rows;
  auto at = [&](int r, int c) { return grid[size_t(r) * cols + c]; };
  auto dist = [&](int64_t a, int64_t b) { return (mesh.vertices[a] - mesh.vertices[b]).norm(); };
  std::vector<double> steps;
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const int64_t a = at(r, c);
      if (a < 0) continue;
      if (c + 1 < cols && at(r, c + 1) >= 0) steps.push_back(dist(a, at(r, c + 1)));
      if (r + 1 < rows && at(r + 1, c) >= 0) steps.push_back(dist(a, at(r + 1, c)));
    }
  RangeGridReport rep;
  rep.num_cols = cols;
  rep.num_rows = rows;
  rep.num_vertices = mesh.vertices.size();
  rep.valid_cells =
      size_t(std::count_if(grid.begin(), grid.end(), [](int64_t v) { return v >= 0; }));
  if (!steps.empty()) rep.median_step = Median(std::move(steps));
  const double max_edge = options.max_edge_factor * rep.median_step;
  auto add = [&](int64_t a, int64_t b, int64_t c) {
    const double longest = std::max({dist(a, b), dist(b, c), dist(c, a)});
    if (!(longest <= max_edge) || longest == 0) {
      ++rep.skipped_discontinuity;
      return;
    }
    mesh.triangles.push_back({uint32_t(a), uint32_t(b), uint32_t(c)});
  };
  // Quad corners: a = (r, c), b = (r, c+1), d = (r+1, c), e = (r+1, c+1); the winding a, b, e /
  // a, e, d is consistent over the grid and flipped below if it faces away from the scanner.
  for (int r = 0; r + 1 < rows; ++r)
    for (int c = 0; c + 1 < cols; ++c) {
      const int64_t a = at(r, c), b = at(r, c + 1), d = at(r + 1, c), e = at(r + 1, c + 1);
      const int valid = (a >= 0) + (b >= 0) + (d >= 0) + (e >= 0);
      if (valid < 3) continue;
      if (valid == 4) {
        if (dist(a, e) <= dist(b, d)) {
          add(a, b, e);
          add(a, e, d);
        } else {
          add(a, b, d);
          add(b, e, d);
        }
      } else if (a < 0) {
        add(b, e, d);
      } else if (b < 0) {
        add(a, e, d);
      } else if (d < 0) {
        add(a, b, e);
      } else {
        add(a, b, d);
      }
    }
  Vec3 mean_normal = Vec3::Zero();
  for (const auto& t : mesh.triangles)
    mean_normal += (mesh.vertices[t[1]] - mesh.vertices[t[0]])
                       .cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
  if (mean_normal.dot(options.towards_scanner) < 0)
    for (auto& t : mesh.triangles) std::swap(t[1], t[2]);
  rep.triangles = mesh.triangles.size();
  rep.seconds = timer.Seconds();
  LogDebug(name, ": range grid ", cols, " x ", rows, ", ", rep.num_vertices, " vertices, ",
           rep.triangles, " triangles, ", rep.skipped_discontinuity,
           " skipped at discontinuities (median step ", rep.median_step, ")");
  if (report) *report = rep;
  return mesh;
}

}  // namespace lensqc::metrology
