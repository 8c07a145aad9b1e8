#include "reports/csv.h"

#include <charconv>
#include <cmath>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"

namespace lensqc::reports {

std::string CsvField(std::string_view text) {
  if (text.find_first_of(",\"\n\r") == std::string_view::npos) return std::string(text);
  std::string out = "\"";
  for (char c : text) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

void AppendCsvNumber(std::string& out, double v, int significant_digits) {
  if (!std::isfinite(v)) return;
  char text[64];
  // std::to_chars in the general format with a precision writes what printf's %.*g does, in no
  // locale, at a tenth of an ostream's cost (deviations.csv of 40 000 points: 0.17 s before).
  const std::to_chars_result r =
      std::to_chars(text, text + sizeof text, v, std::chars_format::general, significant_digits);
  out.append(text, r.ptr);
}

std::string CsvNumber(double v, int significant_digits) {
  std::string out;
  AppendCsvNumber(out, v, significant_digits);
  return out;
}

void WriteCsv(const CsvTable& table, const std::filesystem::path& path) {
  for (const std::string& c : table.columns)
    if (c.empty() || c.find_first_of(",\"\n\r") != std::string::npos)
      throw InvalidInputError(Str(path.string(), ": bad CSV column name '", c, "'"));
  for (size_t r = 0; r < table.rows.size(); ++r)
    if (table.rows[r].size() != table.columns.size())
      throw InvalidInputError(Str(path.string(), ": row ", r, " has ", table.rows[r].size(),
                                  " values for ", table.columns.size(), " columns"));
  if (table.significant_digits < 1 || table.significant_digits > 17)
    throw InvalidInputError(Str(path.string(), ": CSV significant digits ",
                                table.significant_digits, " (must be in [1, 17])"));
  WriteFileAtomically(path, [&](std::ostream& out) {
    std::string text;
    for (size_t c = 0; c < table.columns.size(); ++c) (text += c ? "," : "") += table.columns[c];
    text += '\n';
    for (const auto& row : table.rows) {
      for (size_t c = 0; c < row.size(); ++c) {
        if (c) text += ',';
        AppendCsvNumber(text, row[c], table.significant_digits);
      }
      text += '\n';
      if (text.size() > (size_t{1} << 20)) {
        out.write(text.data(), static_cast<std::streamsize>(text.size()));
        text.clear();
      }
    }
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
  });
}

}  // namespace lensqc::reports
