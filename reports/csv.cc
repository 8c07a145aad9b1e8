#include "reports/csv.h"

#include <algorithm>
#include <charconv>
#include <cmath>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/parallel.h"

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
  for (size_t r = 0; r < table.rows.size(); ++r)
    if (table.rows[r].size() != table.columns.size())
      throw InvalidInputError(Str(path.string(), ": row ", r, " has ", table.rows[r].size(),
                                  " values for ", table.columns.size(), " columns"));
  WriteCsvRows(table.columns, table.rows.size(),
               [&](size_t r, double* values) {
                 std::copy(table.rows[r].begin(), table.rows[r].end(), values);
               },
               path, table.significant_digits);
}

void WriteCsvRows(const std::vector<std::string>& columns, size_t rows, const CsvRowFill& fill,
                  const std::filesystem::path& path, int significant_digits) {
  for (const std::string& c : columns)
    if (c.empty() || c.find_first_of(",\"\n\r") != std::string::npos)
      throw InvalidInputError(Str(path.string(), ": bad CSV column name '", c, "'"));
  if (significant_digits < 1 || significant_digits > 17)
    throw InvalidInputError(Str(path.string(), ": CSV significant digits ", significant_digits,
                                " (must be in [1, 17])"));
  WriteFileAtomically(path, [&](std::ostream& out) {
    std::string header;
    for (size_t c = 0; c < columns.size(); ++c) (header += c ? "," : "") += columns[c];
    header += '\n';
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    // Rows made and formatted in blocks on all cores, written in order: the same bytes on any
    // machine. A batch of blocks at a time bounds the text held (a million rows are 200 MB of it).
    constexpr size_t kBlockRows = 8192, kBlocksPerBatch = 16;
    const size_t blocks = (rows + kBlockRows - 1) / kBlockRows;
    std::vector<std::string> text(kBlocksPerBatch);
    for (size_t first = 0; first < blocks; first += kBlocksPerBatch) {
      const size_t count = std::min(kBlocksPerBatch, blocks - first);
      ParallelFor(count,
                  [&](size_t begin, size_t end) {
                    std::vector<double> row(columns.size());
                    for (size_t b = begin; b < end; ++b) {
                      std::string& t = text[b];
                      t.clear();
                      const size_t r0 = (first + b) * kBlockRows;
                      const size_t r1 = std::min(rows, r0 + kBlockRows);
                      for (size_t r = r0; r < r1; ++r) {
                        fill(r, row.data());
                        for (size_t c = 0; c < row.size(); ++c) {
                          if (c) t += ',';
                          AppendCsvNumber(t, row[c], significant_digits);
                        }
                        t += '\n';
                      }
                    }
                  },
                  {.min_items_per_thread = 1});
      for (size_t b = 0; b < count; ++b)
        out.write(text[b].data(), static_cast<std::streamsize>(text[b].size()));
    }
  });
}

}  // namespace lensqc::reports
