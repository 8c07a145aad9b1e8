// The browsable index of a batch: one self-contained index.html (inline CSS and a small inline
// script that sorts the table by a clicked column; no external resources, works offline from the
// file system) listing every lens with its verdict, key figures and a thumbnail of its deviation
// map linked relative to the index.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace lensqc::reports {

// One table row. Figures are NaN where unknown (a lens that could not be checked).
struct IndexRow {
  std::string lens_id;
  std::string verdict;         // "pass", "fail", "indeterminate", "error" or "not run"
  std::string status;          // "checked", "skipped (in history)", "not run"
  std::string reason;          // why the verdict
  double rms_um = 0, pv_um = 0, mean_sphere_p95_dpt = 0, cylinder_p95_dpt = 0;
  long outliers = 0, points_used = 0;
  double seconds = 0;          // check time
  std::string thumbnail_href;  // relative to the index ("lenses/L1/thumb.png"); empty: none
  std::string report_href;     // the lens's report.png; empty: none
  std::string result_href;     // the lens's result.json; empty: none
};

struct IndexPage {
  std::string title;                       // <title> and heading
  std::vector<std::string> summary_lines;  // under the heading (counts, scale, time)
  std::vector<IndexRow> rows;              // in the order shown before any sorting
};

// Text with &, <, >, " and ' escaped for HTML content and attribute values.
std::string HtmlEscape(std::string_view text);

// Writes the page atomically. Throws IoError.
void WriteIndexHtml(const IndexPage& page, const std::filesystem::path& path);

}  // namespace lensqc::reports
