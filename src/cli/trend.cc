// lensqc trend: SPC control charts, capability and yield from a QC history (qc/plant/trend.h).
#include "qc/plant/trend.h"

#include <iostream>

#include "cli/commands.h"
#include "core/errors.h"
#include "core/text.h"

namespace lensqc::cli {

int RunTrend(const std::vector<std::string>& argv) {
  // The criteria from the figures table (qc/check/figures.h), not a list of our own.
  Args args("trend",
            "Reads a QC history (the database batch writes) and writes, into --out, per group\n"
            "and criterion (" + qc::TrendCoreCriteria() + "\n"
            "and the lens-level figures of summary.csv) an individuals / moving-range\n"
            "control chart (charts/*.png, rule breaks in red), capability.csv (group,\n"
            "criterion, n, mean, s, cp, cpk, pp, ppk; group 'all' for the whole selection;\n"
            "from 25 lenses on), yield.png (yield per day, reasons for failure) and\n"
            "trend.html linking them.\n"
            "A lens checked again with the same files counts once (its latest check).\n"
            "The history is only read (an older schema is refused: 'lensqc history migrate').");
  args.Option("db", "PATH", "history database (a batch's OUT/history.sqlite)")
      .Option("out", "DIR", "output folder (created)")
      .Option("by", "KEY", "groups: design, station, generator or day", "design")
      .Option("since", "DATE", "first day (YYYY-MM-DD, UTC) of the checks taken")
      .Option("until", "DATE", "last day (YYYY-MM-DD, UTC) of the checks taken");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("db")) throw UsageError("trend needs --db PATH");
  if (!args.Has("out")) throw UsageError("trend needs --out DIR");
  qc::TrendOptions options;
  options.db = args.Get("db");
  options.out_dir = args.Get("out");
  options.by = qc::ParseTrendGrouping(args.Get("by"), "--by");
  options.since = args.Get("since");
  options.until = args.Get("until");
  const qc::TrendResult r = qc::RunTrend(options);
  const size_t groups = r.groups.size() - 1;  // besides "all"
  std::cout << r.lenses << " lenses in " << groups << (groups == 1 ? " group" : " groups") << " by "
            << ToString(options.by) << " (" << r.rows_read << " history rows, " << r.rows_superseded
            << " older checks of the same files left out)\n  " << r.charts_written
            << " control charts, capability " << r.capability_csv.string() << ", yield "
            << r.yield_png.string() << "\n  " << r.html.string() << "\n";
  if (r.dispositions_applied)
    std::cout << "  yield " << Percent(static_cast<double>(r.pass) / r.lenses) << " as checked, "
              << Percent(static_cast<double>(r.pass_after_disposition) / r.lenses) << " after the dispositions of "
              << r.dispositions_applied << (r.dispositions_applied == 1 ? " lens\n" : " lenses\n");
  return kExitOk;
}

}  // namespace lensqc::cli
