// Machine-readable tables: numeric CSV with a header line, written atomically.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace lensqc::reports {

struct CsvTable {
  std::vector<std::string> columns;       // header names (no commas or quotes)
  std::vector<std::vector<double>> rows;  // each row has columns.size() values; NaN -> empty
  int significant_digits = 10;            // enough for 0.1 nm on 100 mm coordinates
};

// Throws InvalidInputError for a row of the wrong width or a bad column name, IoError on I/O.
void WriteCsv(const CsvTable& table, const std::filesystem::path& path);

}  // namespace lensqc::reports
