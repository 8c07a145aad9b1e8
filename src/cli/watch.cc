// lensqc watch: the measuring station's hot folder. Every measurement file that arrives in a
// folder is checked on a warm station (EGL context and designs kept between lenses) into the same
// outputs and history as a batch; one line per file on stdout.
#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/plant/watch.h"

namespace lensqc::cli {
namespace {

std::atomic<bool> g_stop{false};

// The first Ctrl-C or SIGTERM lets the lens in progress finish; a second one ends the process
// at once, its temporary files removed (the outputs of that lens are then missing, and it has no
// row in the history, so it is checked again when the watch starts again).
extern "C" void OnStopSignal(int sig) {
  if (!g_stop.exchange(true)) return;
  RemoveRegisteredTemporaries();
  std::signal(sig, SIG_DFL);
  std::raise(sig);
}

std::string Figure(const char* name, double v, int precision) {
  if (!std::isfinite(v)) return "";
  std::ostringstream out;
  out << " " << name << "=" << std::fixed << std::setprecision(precision) << v;
  return out.str();
}

// One line per file, written whole: id, verdict, the key figures and the latency.
std::string ResultLine(const qc::WatchFileResult& f) {
  const qc::HistoryRecord& r = f.lens.record;
  std::ostringstream line;
  if (f.outcome == qc::WatchOutcome::kRejected && f.lens.lens_id.empty()) {
    line << qc::PrintableName(f.file_name) << " rejected";
  } else {
    line << f.lens.lens_id << " " << ToString(r.verdict);
    if (f.outcome == qc::WatchOutcome::kSkipped) line << " skipped";
    // The key figures of the figures table, by the names of summary.csv and the history.
    for (const qc::FigureSpec* figure : qc::FiguresOffered(qc::kInStationLine))
      line << Figure(std::string(figure->name).c_str(), r.figures.Get(figure->name),
                     figure->decimals);
    if (r.verdict != qc::Verdict::kError)
      line << " points=" << static_cast<long long>(r.figures.Get("points_used")) << "/"
           << static_cast<long long>(r.figures.Get("points_read"));
    if (f.outcome == qc::WatchOutcome::kRejected) line << " rejected";
    if (f.outcome == qc::WatchOutcome::kChecked)
      line << Figure("check_s", f.times.check_s, 3) << Figure("outputs_s", f.times.outputs_s, 3)
           << Figure("record_s", f.times.record_s, 3);
  }
  line << " file=" << qc::PrintableName(f.file_name) << Figure("station_s", f.station_s, 3)
       << Figure("latency_s", f.latency_s, 3);
  // Where the lens's outputs are, and why it did not pass (issue 33.4): the station's operator
  // reads this line, not result.json. The reason last, quoted, its quotes doubled.
  if (!f.lens.lens_id.empty() && !f.lens.output_dir.empty())
    line << " out=" << qc::PrintableName(f.lens.output_dir.string());
  const std::string why = f.outcome == qc::WatchOutcome::kRejected && f.lens.lens_id.empty()
                              ? f.reason
                              : r.verdict == qc::Verdict::kPass ? std::string() : r.reason;
  if (!why.empty()) {
    std::string quoted;
    for (char c : why) quoted += c == '"' ? std::string("\"\"") : std::string(1, c == '\n' ? ' ' : c);
    line << " reason=\"" << quoted << "\"";
  }
  line << "\n";
  return line.str();
}

}  // namespace

int RunWatch(const std::vector<std::string>& argv) {
  Args args("watch",
            "A measuring station's hot folder: every measurement file (.xyz, .csv, .ply) written\n"
            "and closed in DIR, renamed into it, or already there at the start is checked (see\n"
            "'lensqc check') on a warm station (the depth renderer and the designs are prepared\n"
            "once), into OUT/lenses/<lens_id>/ and a row of the history, as 'lensqc batch' does;\n"
            "one line per file on stdout. The design: --manifest CSV (the line whose 'measured'\n"
            "column has the file's name gives lens_id, design and per-lens options), or --design\n"
            "FILE (every file; lens id = the file's name without extension), or several --design\n"
            "(the one whose name without extension, followed by '-', '_' or '.', begins the file's\n"
            "name). A file that cannot be checked is moved to DIR/rejected/ with a .reason.txt and\n"
            "a line in OUT/rejects.csv. A file whose check is already in the history is skipped.\n"
            "After each lens, OUT/summary.csv, summary.json and index.html show the lenses of\n"
            "this watch (as 'lensqc batch' writes them), and its file is moved to DIR/done/ (or\n"
            "--done-dir; '~2', ... appended to a name already there), unless --keep-measured.\n"
            "Ctrl-C or SIGTERM: the lens in progress is finished, then the watch ends (exit 0).");
  args.Positional("DIR", "the folder to watch")
      .Option("manifest", "CSV", "lenses by their measurement's file name")
      .RepeatedOption("design", "FILE", "design of the lenses (see above)")
      .Option("out", "DIR", "output folder (created)")
      .Option("db", "PATH", "history database (default: OUT/history.sqlite)")
      .Option("settle-s", "S",
              "a file written in DIR, or found there at the start, is taken once its size and "
              "last change have stayed the same for S seconds (a file renamed in: at once)", "2")
      .Option("done-dir", "DIR2",
              "where a checked file is moved (default: DIR/done; created; never over a file)")
      .Flag("keep-measured", "leave checked files in DIR (not moved to the done folder)");
  AddCheckSettingsOptions(args);
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("out")) throw UsageError("watch needs --out DIR");
  if (args.Has("manifest") == args.Has("design"))
    throw UsageError("watch needs exactly one of --manifest CSV and --design FILE");

  qc::WatchOptions options;
  options.dir = args.Get("DIR");
  options.defaults = CheckSettingsFrom(args);
  options.out_dir = args.Get("out");
  if (args.Has("db")) options.db_path = args.Get("db");
  options.settle_s = args.GetDouble("settle-s");
  if (args.Has("done-dir")) options.done_dir = args.Get("done-dir");
  options.keep_measured = args.GetFlag("keep-measured");
  for (const std::string& d : args.GetAll("design")) options.designs.emplace_back(d);
  if (args.Has("manifest")) {
    options.manifest = qc::ReadManifest(args.Get("manifest"));
    options.other_inputs.push_back({args.Get("manifest"), "--manifest"});
  }
  if (args.Has("tolerances"))
    options.other_inputs.push_back({args.Get("tolerances"), "--tolerances"});
  options.stop = &g_stop;

  // The check's own info lines would bury the one line per lens; they come with --verbose.
  const LogLevel level = GetLogLevel();
  if (level == LogLevel::kInfo) SetLogLevel(LogLevel::kWarning);
  g_stop = false;
  auto previous_int = std::signal(SIGINT, OnStopSignal);
  auto previous_term = std::signal(SIGTERM, OnStopSignal);
  auto restore = [&] {
    std::signal(SIGINT, previous_int);
    std::signal(SIGTERM, previous_term);
    SetLogLevel(level);
  };
  qc::WatchResult w;
  try {
    options.on_ready = [&](size_t designs, size_t files) {
      // In the log's format; the library's own info lines are silenced while it runs.
      if (level >= LogLevel::kInfo)
        std::fputs(Str("lensqc: info: watching ", options.dir.string(), " (", designs,
                       designs == 1 ? " design" : " designs", " prepared, ", files,
                       " files there; Ctrl-C to stop)\n").c_str(), stderr);
    };
    w = qc::RunWatch(options, [&](const qc::WatchFileResult& f) {
      std::cout << ResultLine(f) << std::flush;
      if (f.outcome == qc::WatchOutcome::kRejected)
        LogWarning("watch: ", qc::PrintableName(f.file_name), ": rejected: ", f.reason,
                   f.moved_to.empty() ? "" : " (moved to " + qc::PrintableName(f.moved_to.string()) + ")");
    });
  } catch (...) {
    restore();
    throw;
  }
  restore();
  LogInfo("watch stopped: ", w.checked, " checked, ", w.skipped, " skipped (already in the history), ",
          w.rejected, " rejected; of the checked and skipped ", w.pass, " pass, ", w.fail, " fail, ",
          w.indeterminate, " indeterminate; history ", w.db_path.string());
  return kExitOk;
}

}  // namespace lensqc::cli
