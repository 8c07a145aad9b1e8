// The result figures of a check, described once (issue 28): the name a figure is stored and
// offered under, its unit, how many decimals its text shows, what it means, how it is read from
// a CheckResult and where it is offered (history columns of both back ends, summary.csv and
// summary.json, the batch index, trend's criteria, watch's line). Every list of figures in the
// plant (schema, summaries, index columns, criteria, help text, docs/figures.md) is derived from
// this table, so that a new figure is one row here, as a new option is one row of options.h.
//
// Two sorts of rows: a figure every check has (a scalar: `value`), and a figure per instance
// (per reference point, per Zernike term, per zone: `family`), whose name holds the family's
// placeholder ("<point>.mean_sphere_error_dpt") and which a check has once per instance.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "qc/check/check.h"

namespace lensqc::qc {

// Where a figure is offered (bits of FigureSpec::offered).
enum FigureOffer : unsigned {
  kInHistoryColumn = 1u,  // a column of the history's table `checks` (SQLite and PostgreSQL)
  kInLensFigures = 2u,    // the lens-level figures: the history's figures_json, summary.csv's
                          // trailing columns, summary.json's "figures" (CheckFigureColumns)
  kInSummary = 4u,        // a fixed column of summary.csv and a key of each summary.json lens
  kInIndex = 8u,          // a column of the batch's index.html
  kInTrend = 16u,         // a criterion of `lensqc trend` (capability.csv, control charts)
  kInStationLine = 32u,   // watch's line per file (name=value)
};

enum class FigureKind {
  kReal,   // a measured value; NaN (NULL, "", null) where not determined
  kCount,  // a whole number every check has (0 where it did not get that far)
};

// Figures once per instance of something a check has several of.
struct FigureFamily {
  std::string_view placeholder;  // in the rows' names: "<point>", "<term>", "<zone>"
  std::string_view meaning;      // what an instance is, for the docs
  // The instances' names in `r` (empty where the stage did not run).
  std::vector<std::string> (*instances)(const CheckResult& r);
};

struct FigureSpec {
  std::string_view name;     // as stored: snake_case with the unit's suffix ("rms_um")
  std::string_view unit;     // for people: "µm", "D", "mm", "°", "s"; "" for a count
  int decimals = 3;          // in text (the index, watch's line)
  std::string_view label;    // short heading for people ("mean sphere dev. P95")
  std::string_view meaning;  // one line
  FigureKind kind = FigureKind::kReal;
  unsigned offered = 0;      // FigureOffer bits
  // The tolerance option (options table) the figure is judged against, trend's upper limit;
  // "" for none.
  std::string_view tolerance;
  // A scalar: its value in `r`, NaN where not determined; null for a family's row.
  double (*value)(const CheckResult& r) = nullptr;
  // Whether `r` has the figure at all (a lens-level stage that did not run leaves its figures
  // out rather than NaN); null: every check that reached a verdict (an error result's value is
  // NaN). EveryCheck: every check, an error too (the counts, the time): such a figure is in
  // every history row (NOT NULL, 0 when unset).
  bool (*present)(const CheckResult& r) = nullptr;
  // A family's row: the family and the value for its instance `i` (index into instances(r)).
  const FigureFamily* family = nullptr;
  double (*instance_value)(const CheckResult& r, size_t i) = nullptr;
  // The history schema version that added the column (kInHistoryColumn): an older database
  // gets it by migration.
  int history_since_version = 1;

  bool Offered(FigureOffer where) const { return (offered & where) != 0; }
  bool InEveryRow() const;
  // "RMS (µm)", "outliers": the label with the unit, as a heading.
  std::string Heading() const;
};

// FigureSpec::present of the figures every check has, an error too.
bool EveryCheck(const CheckResult& r);

// Every result figure, in the order the outputs list them (summary.csv's fixed figure columns
// are the kInSummary rows in this order). A family's rows are consecutive.
const std::vector<FigureSpec>& ResultFigureTable();

// The rows offered at `where`, in table order.
std::vector<const FigureSpec*> FiguresOffered(FigureOffer where);

// The row named `name` (a family's row by its name with the placeholder); null if none.
const FigureSpec* FindFigure(std::string_view name);

// The value of a scalar figure in `r` under the table's rules: NaN for a real of an error
// result or one `present` says `r` lacks.
double FigureValue(const FigureSpec& figure, const CheckResult& r);

// The rows' names offered at `where`, joined by ", " ("rms_um, pv_um, ...") for help texts.
std::string FigureNameList(FigureOffer where);

// Where a figure is offered, in words ("history column, summary.csv/json, trend (limit: ...)"),
// for `lensqc tables figures` and docs/figures.md.
std::string FigureOfferedText(const FigureSpec& figure);

// The values of the history-column figures (kInHistoryColumn) of a row, keyed by the table's
// names. Every column starts unset: NaN for a real, 0 for a count.
class FigureValues {
 public:
  FigureValues();
  // The value of `name`; throws std::logic_error for a name that is not a history column (a
  // programming error, not input).
  double Get(std::string_view name) const;
  void Set(std::string_view name, double value);

 private:
  size_t IndexOf(std::string_view name) const;
  std::vector<double> values_;  // one per FiguresOffered(kInHistoryColumn), in that order
};

// The history-column figures of a check (FigureValue of each).
FigureValues HistoryFigureValues(const CheckResult& r);

}  // namespace lensqc::qc
