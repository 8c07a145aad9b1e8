#include "metrology/point_file_settings.h"

#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"
#include "core/power.h"

namespace lensqc::metrology {
namespace {

// A plain decimal number: optional sign, digits, optional fraction and exponent; nothing else
// (no hexadecimal, no inf or nan, no trailing characters).
bool ParsePlainDecimal(const std::string& text, double& value) {
  size_t i = 0;
  const size_t n = text.size();
  if (i < n && (text[i] == '+' || text[i] == '-')) ++i;
  size_t digits = 0;
  while (i < n && std::isdigit(static_cast<unsigned char>(text[i]))) ++i, ++digits;
  if (i < n && text[i] == '.') {
    ++i;
    while (i < n && std::isdigit(static_cast<unsigned char>(text[i]))) ++i, ++digits;
  }
  if (digits == 0) return false;
  if (i < n && (text[i] == 'e' || text[i] == 'E')) {
    ++i;
    if (i < n && (text[i] == '+' || text[i] == '-')) ++i;
    size_t exp_digits = 0;
    while (i < n && std::isdigit(static_cast<unsigned char>(text[i]))) ++i, ++exp_digits;
    if (exp_digits == 0) return false;
  }
  if (i != n) return false;
  errno = 0;
  value = std::strtod(text.c_str(), nullptr);
  return errno == 0 && std::isfinite(value);
}

// True for a line that holds data (not blank, not a comment, not a PLY header line).
bool IsDataLine(const std::string& line, bool ply) {
  const size_t first = line.find_first_not_of(" \t\r");
  if (first == std::string::npos) return false;
  if (line[first] == '#') return false;
  if (!ply) return true;
  return line.compare(first, 10, "end_header") == 0;
}

}  // namespace

PointFileSettings ReadPointFileSettings(const std::filesystem::path& path) {
  std::ifstream in = OpenForReading(path, input_kind::kPoints);
  std::string ext = path.extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  const bool ply = ext == ".ply";
  PointFileSettings s;
  std::string line;
  for (long number = 1; number <= 1000 && std::getline(in, line); ++number) {
    if (number == 1 && line.rfind("\xEF\xBB\xBF", 0) == 0) line.erase(0, 3);  // UTF-8 BOM
    if (IsDataLine(line, ply)) break;
    // The comment's text: after a leading '#' (XYZ, CSV) or the word "comment" (PLY).
    const size_t first = line.find_first_not_of(" \t");
    if (first == std::string::npos) continue;
    std::string text_of_comment;
    if (line[first] == '#') text_of_comment = line.substr(first + 1);
    else if (ply && line.compare(first, 8, "comment ") == 0) text_of_comment = line.substr(first + 8);
    else continue;
    std::istringstream words(text_of_comment);
    std::string word;
    while (words >> word) {
      const size_t eq = word.find('=');
      if (eq == std::string::npos) continue;
      const std::string key = word.substr(0, eq), text = word.substr(eq + 1);
      // The keys, with the range a value must lie in (a radius of 0: surface points).
      struct Key {
        const char* name;
        std::optional<double>* target;
        double lo, hi;
        bool lo_inclusive;
      };
      const Key keys[] = {{"aperture_mm", &s.aperture_mm, 0, 1000, false},
                          {"probe_radius_mm", &s.probe_radius_mm, 0, 1000, true},
                          {"refractive_index", &s.refractive_index, 1, 3, false}};
      const Key* k = nullptr;
      for (const Key& candidate : keys)
        if (key == candidate.name) k = &candidate;
      if (!k) continue;
      double v = 0;
      if (!ParsePlainDecimal(text, v) || !((k->lo_inclusive ? v >= k->lo : v > k->lo) && v < k->hi))
        throw InvalidInputError(Str(path.string(), ":", number, ": ", key, "=",
                                    Excerpt(text), " is not a number in ",
                                    k->lo_inclusive ? "[" : "(", k->lo, ", ", k->hi, ")"));
      std::optional<double>* target = k->target;
      if (target->has_value())
        throw InvalidInputError(Str(path.string(), ":", number, ": ", key, " is given twice"));
      *target = v;
    }
  }
  if (in.bad()) throw IoError(path.string() + ": read error");
  return s;
}

PointFileValues ResolvePointFileValues(double given_probe_radius_mm,
                                       double given_refractive_index,
                                       const PointFileSettings& settings,
                                       const std::string& file_name) {
  PointFileValues r{given_probe_radius_mm, given_refractive_index, "the option", "the option"};
  auto resolve = [&](double& value, const std::optional<double>& declared, double fallback,
                     const char* key, std::string& source) {
    if (!std::isnan(value)) return;
    if (declared) {
      value = *declared;
      source = Str(file_name, "'s ", key, " comment");
    } else {
      value = fallback;
      source = "the default";
    }
  };
  resolve(r.probe_radius_mm, settings.probe_radius_mm, 0.0, "probe_radius_mm",
          r.probe_radius_source);
  resolve(r.refractive_index, settings.refractive_index, kDefaultIndex, "refractive_index",
          r.refractive_index_source);
  return r;
}

}  // namespace lensqc::metrology
