// The browsable index of a batch: one self-contained index.html (inline CSS and a small inline
// script; no external resources, works offline from the file system) listing every lens with its
// verdict, when it was checked, key figures, the reason in words and a thumbnail of its deviation
// map linked relative to the index, with the thumbnails' colour scale drawn as a bar with its
// values. The script sorts the table by a clicked column and filters the rows by verdict and by
// lens id text; the filter is kept in the address's fragment ("index.html#verdict=fail,
// indeterminate&id=B7"), so a filtered view can be bookmarked or sent as a link.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "reports/colormap.h"

namespace lensqc::reports {

// A colour scale as the index draws it: a horizontal bar of the palette from `min` (left) to
// `max` (right) with its values.
struct IndexScale {
  double min = 0, max = 0;  // the values at the bar's ends, in `unit`
  std::string unit;         // e.g. "µm"
  Palette palette = Palette::kDiverging;
};

// A figure column of the table, as the caller describes it (the batch: from qc's figures
// table; this module knows no figure).
struct IndexColumn {
  std::string heading;  // "RMS (µm)", "outliers" (escaped here)
  int decimals = 3;     // shown; the sort compares the full value
};

// One table row. Figures are NaN where unknown (a lens that could not be checked).
struct IndexRow {
  std::string lens_id;
  std::optional<Verdict> verdict;  // none: not run
  std::string status;          // "checked", "skipped (in history)", "not run"
  std::vector<std::string> reason_lines;  // why the verdict, in words, one line each
  std::string checked_utc;     // when it was checked, ISO 8601 ("2026-12-14T09:30:00Z"); "": never
  std::vector<double> figures;  // one per IndexPage::figure_columns, in that order
  std::string thumbnail_href;  // relative to the index ("lenses/L1/thumb.png"); empty: none
  // The thumbnail's own colour scale (per-lens scales), drawn under it; unset: the page's scale.
  std::optional<IndexScale> thumbnail_scale;
  std::string report_href;     // the lens's report.png; empty: none
  std::string result_href;     // the lens's result.json; empty: none
};

struct IndexPage {
  std::string title;                       // <title> and heading
  std::vector<std::string> summary_lines;  // under the heading (counts, time)
  // One colour scale for every thumbnail, drawn above the table with `scale_caption`
  // ("thumbnails: deviation from the design; blue below, red above"); unset: none.
  std::optional<IndexScale> scale;
  std::string scale_caption;
  std::vector<IndexColumn> figure_columns;  // after "checked (UTC)", before "status"
  std::vector<IndexRow> rows;              // in the order shown before any sorting
};

// Text with &, <, >, " and ' escaped for HTML content and attribute values.
std::string HtmlEscape(std::string_view text);

// Writes the page atomically. Throws IoError.
void WriteIndexHtml(const IndexPage& page, const std::filesystem::path& path);

}  // namespace lensqc::reports
