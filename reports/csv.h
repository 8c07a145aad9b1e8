// Machine-readable tables: numeric CSV with a header line, written atomically.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

namespace lensqc::reports {

struct CsvTable {
  std::vector<std::string> columns;       // header names (no commas or quotes)
  std::vector<std::vector<double>> rows;  // each row has columns.size() values; NaN -> empty
  int significant_digits = 10;            // enough for 0.1 nm on 100 mm coordinates
};

// One CSV field (RFC 4180): as it is, or quoted with inner quotes doubled when it holds a comma,
// a quote or a line break.
std::string CsvField(std::string_view text);
// A number with `significant_digits` digits (1 to 17) as printf's %.*g writes it in the C locale;
// "" for NaN or infinity. AppendCsvNumber appends it to `out`.
std::string CsvNumber(double v, int significant_digits = 10);
void AppendCsvNumber(std::string& out, double v, int significant_digits);

// Throws InvalidInputError for a row of the wrong width or a bad column name, IoError on I/O.
void WriteCsv(const CsvTable& table, const std::filesystem::path& path);

// The same file from rows made as they are written, so that a scanner's millions are never held
// as a table (a row of 20 values is 184 bytes held, against the 160 it is made from):
// fill(r, values) writes row r's columns.size() values (NaN -> empty); it is called on all
// cores, once per row, and must be thread-safe.
using CsvRowFill = std::function<void(size_t row, double* values)>;
void WriteCsvRows(const std::vector<std::string>& columns, size_t rows, const CsvRowFill& fill,
                  const std::filesystem::path& path, int significant_digits = 10);

}  // namespace lensqc::reports
