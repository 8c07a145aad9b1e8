// SPC trends and capability from the QC history (issue 19): `lensqc trend`. Reads every row of a
// history (qc::History, whatever its backend), keeps the latest check of each lens (a lens whose
// same files were checked again counts once), selects a date range, groups the lenses (by design,
// station, generator or day) and writes, per group and criterion, an individuals / moving-range
// control chart, the capability table capability.csv, a yield-per-day and failure-reasons chart,
// and trend.html tying them together (offline, relative links only).
//
// Criteria: the figures table's trend figures that are history columns (TrendCoreCriteria, in
// the table's order), then the lens-level figures of HistoryRecord::figures_json, named as
// summary.csv names them. A value counts only for a lens
// that was checked (verdict pass, fail or indeterminate) and only when finite; a lens that could
// not be checked (error) counts in the yield alone.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "core/spc.h"
#include "qc/plant/history.h"

namespace lensqc::qc {

// The criteria every check has, comma-separated ("rms_um, pv_um, ..."), for the help text.
std::string TrendCoreCriteria();

enum class TrendGrouping { kDesign, kStation, kGenerator, kDay };
const char* ToString(TrendGrouping g);
// "design", "station", "generator" or "day"; throws InvalidInputError "<label>: 'x' is not one of
// design, station, generator, day".
TrendGrouping ParseTrendGrouping(const std::string& text, const std::string& label);

struct TrendOptions {
  std::string db;                 // the history: an SQLite file (must exist) or a database URL
  std::filesystem::path out_dir;  // where the charts, capability.csv and trend.html go (created)
  TrendGrouping by = TrendGrouping::kDesign;  // the groups besides "all"
  std::string since, until;      // YYYY-MM-DD (UTC, inclusive) of a check's start; "": open
  size_t min_capability_n = 25;  // the least lenses a capability index is computed from
  int chart_width_px = 900, chart_height_px = 560;  // each control chart's PNG

  // Throws InvalidInputError naming the option as typed: --db, --out, --since, --until
  // ("--since: '2026-13-01' is not a date YYYY-MM-DD"), --since after --until.
  void Validate() const;
};

// One criterion's series in one group, in the order the checks were recorded.
struct TrendSeries {
  std::string criterion;                    // "pv_um", "zernike_rms_um", ...
  std::vector<double> values;               // finite values of checked lenses
  std::vector<std::string> lens_ids, days;  // per value
  spc::Specification spec;                  // the rows' common tolerance (NaN: none or they differ)
  bool tolerances_differ = false;           // the rows carried different tolerances: none is used
  spc::IndividualsChart chart;
  spc::Capability capability;
  std::string chart_file;  // relative to the output folder; set when written
  // Where each value's point is in the chart's PNG (pixels), for trend.html's hover titles; set
  // when written.
  std::vector<std::pair<int, int>> chart_points_px;
};

struct TrendGroup {
  std::string name;  // "all", a design, a station, a generator ("(none)" for empty) or a day
  std::string slug;  // file-name-safe and unique: "g03-s1_design.step"
  size_t lenses = 0, pass = 0, fail = 0, indeterminate = 0, error = 0;
  std::vector<TrendSeries> series;  // criteria with at least one value, in criterion order
};

struct TrendDay {
  std::string day;  // YYYY-MM-DD
  size_t pass = 0, fail = 0, indeterminate = 0, error = 0;  // as checked
  // After the dispositions (issue 32): a lens whose check's latest disposition is accept counts
  // as a pass, reject or recheck as none; a lens without one as its verdict.
  size_t pass_after_disposition = 0;
};

struct TrendReason {
  std::string reason;   // a failure reason with its numbers removed: "pv_um exceeds its limit"
  Verdict verdict = Verdict::kFail;  // fail, indeterminate or error
  size_t lenses = 0;
};

// What was computed (and, after WriteTrend, written).
struct TrendResult {
  size_t rows_read = 0;            // history rows
  size_t rows_superseded = 0;      // older checks of a lens checked again with the same files
  size_t lenses = 0;               // lenses in the selection (latest check each, within the dates)
  std::vector<TrendGroup> groups;  // "all" first, then the groups by name
  std::vector<TrendDay> days;      // in date order
  size_t dispositions_applied = 0;  // selected lenses whose check has a disposition
  size_t pass = 0, pass_after_disposition = 0;  // over the selection (yield as checked, after)
  std::vector<TrendReason> reasons;  // fails, then indeterminates, then errors; most frequent first
  std::filesystem::path capability_csv, yield_png, html;
  size_t charts_written = 0;
};

// The reason categories of a non-pass row (numbers, parenthesised details and file paths
// removed), each once.
std::vector<std::string> ReasonCategories(const HistoryRecord& row);

// Everything computed from rows (as History::All returns them). Throws InvalidInputError if no
// lens lies in the selection.
// `dispositions` (History::Dispositions, in their order): the latest of a check decides after.
TrendResult ComputeTrend(const std::vector<HistoryRecord>& rows, const TrendOptions& options,
                         const std::vector<Disposition>& dispositions = {});

// Writes the charts, capability.csv, yield.png and trend.html into options.out_dir (every file
// atomically). Throws IoError.
void WriteTrend(TrendResult& result, const TrendOptions& options);

// Validate, read the history, compute, write: nothing is written before the history has been read
// and the selection computed. Throws InvalidInputError (options, an empty selection), IoError
// (the history cannot be opened or read, an output cannot be written).
TrendResult RunTrend(const TrendOptions& options);

}  // namespace lensqc::qc
