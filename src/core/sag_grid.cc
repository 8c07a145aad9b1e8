#include "core/sag_grid.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <limits>
#include <sstream>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"

namespace lensqc {
namespace {

constexpr double kMaxSagGridSideMm = 1000.0;  // a lens blank is 20-120 mm across

std::vector<std::string> Split(const std::string& text, char sep) {
  std::vector<std::string> out;
  size_t start = 0;
  while (true) {
    const size_t at = text.find(sep, start);
    out.push_back(text.substr(start, at == std::string::npos ? std::string::npos : at - start));
    if (at == std::string::npos) return out;
    start = at + 1;
  }
}

std::string Trim(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t");
  if (a == std::string::npos) return "";
  return s.substr(a, s.find_last_not_of(" \t") - a + 1);
}

// A number of the whole field (from_chars: no locale, no leading '+', no trailing text).
bool ParseDouble(const std::string& field, double* value) {
  const char* begin = field.data();
  const char* end = begin + field.size();
  if (begin != end && *begin == '+') ++begin;
  const auto [ptr, ec] = std::from_chars(begin, end, *value);
  return ec == std::errc() && ptr == end && std::isfinite(*value);
}

bool ParseInt(const std::string& field, int* value) {
  const auto [ptr, ec] = std::from_chars(field.data(), field.data() + field.size(), *value);
  return ec == std::errc() && ptr == field.data() + field.size();
}

}  // namespace

size_t SagGrid::KnownCount() const {
  size_t n = 0;
  for (double z : z_mm) n += std::isfinite(z) ? 1 : 0;
  return n;
}

void SagGrid::Validate(const std::string& where) const {
  if (columns < 2 || rows < 2)
    throw InvalidInputError(
        Str(where, ": a sag grid needs at least 2 columns and 2 rows, got ", columns, " x ", rows));
  if (!(width_mm > 0) || !(height_mm > 0) || !std::isfinite(width_mm) || !std::isfinite(height_mm))
    throw InvalidInputError(Str(where, ": grid width and height must be positive, got ", width_mm,
                                " x ", height_mm, " mm"));
  if (z_mm.size() != static_cast<size_t>(columns) * static_cast<size_t>(rows))
    throw InvalidInputError(
        Str(where, ": ", z_mm.size(), " values for a ", columns, " x ", rows, " grid"));
  if (eye != "R" && eye != "L")
    throw InvalidInputError(Str(where, ": eye must be R or L, got '", Excerpt(eye), "'"));
  if (surface.empty() || surface.find_first_of(";= \t\r\n") != std::string::npos)
    throw InvalidInputError(
        Str(where, ": surface must be one token such as F or B, got '", Excerpt(surface), "'"));
  for (double z : z_mm)
    if (std::isinf(z)) throw InvalidInputError(where + ": a sag value is infinite");
}

std::string FormatSagGrid(const SagGrid& grid, const SagGridWriteOptions& options) {
  grid.Validate();
  if (options.decimals < 0 || options.decimals > 9)
    throw InvalidInputError(Str("sag grid decimals must be 0 to 9, got ", options.decimals));
  std::string out;
  char buffer[64];
  std::snprintf(buffer, sizeof buffer, "SURFMT=1;%s;%s;%d;%d;%.6f;%.6f\r\n", grid.eye.c_str(),
                grid.surface.c_str(), grid.columns, grid.rows, grid.width_mm, grid.height_mm);
  out += buffer;
  for (int r = 0; r < grid.rows; ++r) {
    out += "ZZ=";
    for (int c = 0; c < grid.columns; ++c) {
      if (c) out += ';';
      const double z = grid.At(c, r);
      if (std::isnan(z)) {
        out += '?';
        continue;
      }
      std::snprintf(buffer, sizeof buffer, "%.*f", options.decimals, z);
      // "-0.000000" reads back as 0 anyway; print it as a plain 0 so files compare equal.
      std::string text = buffer;
      if (text.find_first_not_of("-0.") == std::string::npos && text[0] == '-') text.erase(0, 1);
      out += text;
    }
    out += "\r\n";
  }
  return out;
}

void WriteSagGrid(const SagGrid& grid,
                  const std::filesystem::path& path,
                  const SagGridWriteOptions& options) {
  const std::string text = FormatSagGrid(grid, options);
  WriteFileAtomically(path, text);
}

SagGrid ParseSagGrid(const std::string& text, const std::string& where) {
  SagGrid grid;
  bool have_header = false;
  int zz_records = 0;
  long header_line = 0;
  std::istringstream in(text);
  std::string line;
  long number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (number == 1 && line.rfind("\xEF\xBB\xBF", 0) == 0) line.erase(0, 3);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (Trim(line).empty()) continue;
    const size_t eq = line.find('=');
    if (eq == std::string::npos)
      throw InvalidInputError(
          AtLine(where, number, "not a LABEL=value record: '" + Excerpt(line) + "'"));
    const std::string label = Trim(line.substr(0, eq));
    const std::vector<std::string> fields = Split(line.substr(eq + 1), ';');
    if (label == "SURFMT") {
      if (have_header)
        throw InvalidInputError(AtLine(
            where, number, Str("a second SURFMT record (the first is on line ", header_line, ")")));
      if (fields.size() < 7)
        throw InvalidInputError(AtLine(where, number,
                                       Str("SURFMT needs 7 fields (format;eye;surface;"
                                           "columns;rows;width;height), got ",
                                           fields.size())));
      int format = 0;
      if (!ParseInt(Trim(fields[0]), &format) || format != 1)
        throw InvalidInputError(AtLine(where, number,
                                       "SURFMT format '" + Excerpt(Trim(fields[0])) +
                                           "' is not supported (lensqc reads format 1: "
                                           "sag values in ZZ records)"));
      grid.eye = Trim(fields[1]);
      grid.surface = Trim(fields[2]);
      if (!ParseInt(Trim(fields[3]), &grid.columns) || !ParseInt(Trim(fields[4]), &grid.rows))
        throw InvalidInputError(
            AtLine(where, number, "SURFMT columns and rows must be whole numbers"));
      if (!ParseDouble(Trim(fields[5]), &grid.width_mm) ||
          !ParseDouble(Trim(fields[6]), &grid.height_mm))
        throw InvalidInputError(
            AtLine(where, number, "SURFMT width and height must be numbers (mm)"));
      if (grid.columns < 2 || grid.rows < 2 || grid.columns > 100000 || grid.rows > 100000 ||
          static_cast<long long>(grid.columns) * grid.rows > 50'000'000)
        throw InvalidInputError(AtLine(where, number,
                                       Str("SURFMT grid ", grid.columns, " x ", grid.rows,
                                           ": expected 2 to 100000 nodes each way, "
                                           "at most 5e7 in all")));
      try {  // the header's fields alone: nothing is allocated from counts the file claims
        SagGrid header = grid;
        header.columns = header.rows = 2;
        header.z_mm.assign(4, 0.0);
        header.Validate("SURFMT");
      } catch (const InvalidInputError& e) {
        throw InvalidInputError(AtLine(where, number, e.what()));
      }
      // DCS sag grids are in mm; a blank is 20-120 mm across. A grid in micrometres reads as
      // metres across: said here, not later as a design that cannot be tessellated or a
      // measurement in the wrong unit.
      if (grid.width_mm > kMaxSagGridSideMm || grid.height_mm > kMaxSagGridSideMm)
        throw InvalidInputError(AtLine(
            where, number,
            Str("SURFMT grid ", grid.width_mm, " x ", grid.height_mm, " mm, more than the ",
                kMaxSagGridSideMm, " mm a lens blank can be: DCS sag grids are in mm (is this "
                "file in micrometres?)")));
      have_header = true;
      header_line = number;
    } else if (label == "ZZ") {
      if (!have_header)
        throw InvalidInputError(AtLine(where, number, "a ZZ record before the SURFMT record"));
      if (zz_records == grid.rows)
        throw InvalidInputError(AtLine(
            where, number, Str("more ZZ records than the ", grid.rows, " rows SURFMT declares")));
      if (static_cast<int>(fields.size()) != grid.columns)
        throw InvalidInputError(AtLine(where, number,
                                       Str("ZZ record with ", fields.size(),
                                           " values, SURFMT declares ", grid.columns, " columns")));
      for (size_t c = 0; c < fields.size(); ++c) {
        const std::string f = Trim(fields[c]);
        double z = std::numeric_limits<double>::quiet_NaN();
        if (f != "?" && !ParseDouble(f, &z))
          throw InvalidInputError(
              AtLine(where, number,
                     Str("value ", c + 1, " '", Excerpt(f), "' is neither a number nor '?'")));
        grid.z_mm.push_back(z);
      }
      ++zz_records;
    }
    // Any other DCS record (DZX/DZY/DZXY slopes, job data) carries nothing lensqc reads.
  }
  if (!have_header) throw InvalidInputError(where + ": no SURFMT record (not a DCS surface file)");
  if (zz_records != grid.rows)
    throw InvalidInputError(AtLine(
        where, number, Str(zz_records, " ZZ records, SURFMT declares ", grid.rows, " rows")));
  return grid;
}

SagGrid ReadSagGrid(const std::filesystem::path& path) {
  std::ifstream in = OpenForReading(path, input_kind::kSagGrid);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw IoError(path.string() + ": read failed");
  return ParseSagGrid(text, path.string());
}

}  // namespace lensqc
