// The one PLY header parser, shared by the point-set reader (point_set_io.h) and the range-grid
// reader (range_grid_ply.h): magic, format, elements with their scalar and list properties,
// comments and obj_info lines, end_header. A UTF-8 byte-order mark before the magic is skipped and
// CR, LF or CRLF end header lines. Every malformed line is an error naming it.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace lensqc::metrology {

enum class PlyType { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

// Bytes of one value of `type` in a binary file.
size_t PlySize(PlyType type);

struct PlyProperty {
  std::string name;
  PlyType type = PlyType::kFloat32;  // item type for lists
  bool is_list = false;
  PlyType count_type = PlyType::kUint8;  // lists only
};

struct PlyElement {
  std::string name;
  size_t count = 0;  // the header's claim (the file may hold fewer records)
  std::vector<PlyProperty> properties;
};

enum class PlyEncoding { kAscii, kBinaryLittle, kBinaryBig };

struct PlyHeader {
  PlyEncoding encoding = PlyEncoding::kAscii;
  std::vector<PlyElement> elements;  // in file order
  // "obj_info NAME VALUE..." lines as (NAME, VALUE...), e.g. ("num_cols", "640").
  std::vector<std::pair<std::string, std::string>> obj_info;
  long lines = 0;          // header lines, end_header included
  size_t data_offset = 0;  // byte offset of the first record (after end_header's line end)

  // Index of the element named `name` in `elements`, or elements.size() if none.
  size_t Find(std::string_view name) const;
};

// Parses the header at the start of `data` (the whole file, or at least its header). Throws
// InvalidInputError "path:line: message" for a missing magic, format or end_header, an unknown
// format or type, or a malformed element or property line.
PlyHeader ParsePlyHeader(std::string_view data, const std::string& path);

}  // namespace lensqc::metrology
