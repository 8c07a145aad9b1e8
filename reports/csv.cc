#include "reports/csv.h"

#include <cmath>
#include <iomanip>
#include <locale>
#include <sstream>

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

std::string CsvNumber(double v, int significant_digits) {
  if (!std::isfinite(v)) return "";
  std::ostringstream out;
  out.imbue(std::locale::classic());
  out << std::setprecision(significant_digits) << v;
  return out.str();
}

void WriteCsv(const CsvTable& table, const std::filesystem::path& path) {
  for (const std::string& c : table.columns)
    if (c.empty() || c.find_first_of(",\"\n\r") != std::string::npos)
      throw InvalidInputError(Str(path.string(), ": bad CSV column name '", c, "'"));
  for (size_t r = 0; r < table.rows.size(); ++r)
    if (table.rows[r].size() != table.columns.size())
      throw InvalidInputError(Str(path.string(), ": row ", r, " has ", table.rows[r].size(),
                                  " values for ", table.columns.size(), " columns"));
  WriteFileAtomically(path, [&](std::ostream& out) {
    for (size_t c = 0; c < table.columns.size(); ++c) out << (c ? "," : "") << table.columns[c];
    out << '\n' << std::setprecision(table.significant_digits);
    for (const auto& row : table.rows) {
      for (size_t c = 0; c < row.size(); ++c) {
        if (c) out << ',';
        if (std::isfinite(row[c])) out << row[c];
      }
      out << '\n';
    }
  });
}

}  // namespace lensqc::reports
