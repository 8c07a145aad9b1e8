#include "metrology/ply_header.h"

#include <charconv>

#include "core/errors.h"
#include "core/log.h"
#include "core/text_lines.h"

namespace lensqc::metrology {
namespace {

// Splits on runs of spaces and tabs.
std::vector<std::string_view> Words(std::string_view line) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
    if (j > i) out.push_back(line.substr(i, j - i));
    i = j;
  }
  return out;
}

bool ParsePlyType(std::string_view name, PlyType* type) {
  static const std::pair<const char*, PlyType> kTypes[] = {
      {"char", PlyType::kInt8},      {"int8", PlyType::kInt8},       {"uchar", PlyType::kUint8},
      {"uint8", PlyType::kUint8},    {"short", PlyType::kInt16},     {"int16", PlyType::kInt16},
      {"ushort", PlyType::kUint16},  {"uint16", PlyType::kUint16},   {"int", PlyType::kInt32},
      {"int32", PlyType::kInt32},    {"uint", PlyType::kUint32},     {"uint32", PlyType::kUint32},
      {"float", PlyType::kFloat32},  {"float32", PlyType::kFloat32}, {"double", PlyType::kFloat64},
      {"float64", PlyType::kFloat64}};
  for (const auto& [n, t] : kTypes)
    if (name == n) {
      *type = t;
      return true;
    }
  return false;
}

PlyEncoding ParseFormat(const std::vector<std::string_view>& words,
                        const std::string& path,
                        long n) {
  if (words.size() < 2) throw InvalidInputError(AtLine(path, n, "PLY format line incomplete"));
  if (words[1] == "ascii") return PlyEncoding::kAscii;
  if (words[1] == "binary_little_endian") return PlyEncoding::kBinaryLittle;
  if (words[1] == "binary_big_endian") return PlyEncoding::kBinaryBig;
  throw InvalidInputError(AtLine(path, n, Str("unknown PLY format '", Excerpt(words[1]), "'")));
}

PlyElement ParseElement(const std::vector<std::string_view>& words,
                        const std::string& path,
                        long n) {
  size_t count = 0;
  if (words.size() != 3 ||
      std::from_chars(words[2].data(), words[2].data() + words[2].size(), count).ptr !=
          words[2].data() + words[2].size())
    throw InvalidInputError(AtLine(path, n, "malformed PLY element line"));
  return {std::string(words[1]), count, {}};
}

PlyProperty ParseProperty(const std::vector<std::string_view>& words,
                          const std::string& path,
                          long n) {
  PlyProperty prop;
  if (words.size() == 5 && words[1] == "list") {
    prop.is_list = true;
    if (!ParsePlyType(words[2], &prop.count_type) || !ParsePlyType(words[3], &prop.type))
      throw InvalidInputError(AtLine(path, n, "unknown PLY list property type"));
    prop.name = words[4];
  } else if (words.size() == 3) {
    if (!ParsePlyType(words[1], &prop.type))
      throw InvalidInputError(
          AtLine(path, n, Str("unknown PLY property type '", Excerpt(words[1]), "'")));
    prop.name = words[2];
  } else {
    throw InvalidInputError(AtLine(path, n, "malformed PLY property line"));
  }
  return prop;
}

std::string Rest(const std::vector<std::string_view>& words, size_t from) {
  std::string out;
  for (size_t i = from; i < words.size(); ++i)
    out += (out.empty() ? "" : " ") + std::string(words[i]);
  return out;
}

}  // namespace

size_t PlySize(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8:
      return 1;
    case PlyType::kInt16:
    case PlyType::kUint16:
      return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32:
      return 4;
    case PlyType::kFloat64:
      return 8;
  }
  return 0;
}

size_t PlyHeader::Find(std::string_view name) const {
  for (size_t e = 0; e < elements.size(); ++e)
    if (elements[e].name == name) return e;
  return elements.size();
}

PlyHeader ParsePlyHeader(std::string_view data, const std::string& path) {
  TextLines lines(data);
  std::string_view line;
  if (!lines.Next(&line) || Words(line).size() != 1 || Words(line)[0] != "ply")
    throw InvalidInputError(AtLine(path, 1, "not a PLY file (first line is not 'ply')"));
  PlyHeader h;
  bool have_format = false, have_end = false;
  while (lines.Next(&line)) {
    const std::vector<std::string_view> words = Words(line);
    if (words.empty()) continue;
    const long n = lines.number();
    if (words[0] == "comment") continue;
    if (words[0] == "end_header") {
      have_end = true;
      break;
    }
    if (words[0] == "obj_info") {
      if (words.size() >= 2) h.obj_info.emplace_back(std::string(words[1]), Rest(words, 2));
    } else if (words[0] == "format") {
      h.encoding = ParseFormat(words, path, n);
      have_format = true;
    } else if (words[0] == "element") {
      h.elements.push_back(ParseElement(words, path, n));
    } else if (words[0] == "property") {
      if (h.elements.empty())
        throw InvalidInputError(AtLine(path, n, "PLY property before any element"));
      h.elements.back().properties.push_back(ParseProperty(words, path, n));
    } else {
      throw InvalidInputError(
          AtLine(path, n, Str("unexpected PLY header line '", Excerpt(line), "'")));
    }
  }
  if (!have_format) throw InvalidInputError(AtLine(path, 0, "PLY header has no format line"));
  if (!have_end) throw InvalidInputError(AtLine(path, 0, "PLY header has no end_header line"));
  h.lines = lines.number();
  h.data_offset = lines.position();
  return h;
}

}  // namespace lensqc::metrology
