// lensqc batch: factory QC of many lenses from a manifest CSV or a folder layout, in parallel,
// resumable through the history database, with summary.csv, summary.json and index.html.
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <thread>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/plant/batch.h"

namespace lensqc::cli {
namespace {

std::atomic<bool> g_stop{false};

extern "C" void OnInterrupt(int) { g_stop = true; }

std::string Duration(double seconds) {
  if (!std::isfinite(seconds)) return "--";
  const long s = std::lround(seconds);
  std::ostringstream out;
  if (s >= 3600) out << s / 3600 << "h" << std::setw(2) << std::setfill('0') << (s / 60) % 60 << "m";
  else if (s >= 60) out << s / 60 << "m" << std::setw(2) << std::setfill('0') << s % 60 << "s";
  else out << s << "s";
  return out.str();
}

// One line redrawn in place on a terminal; one log line per lens otherwise (a log file, CI).
class ProgressReporter {
 public:
  explicit ProgressReporter(bool terminal) : terminal_(terminal) {}
  ~ProgressReporter() { Finish(); }

  void operator()(const qc::BatchProgress& p) {
    const qc::BatchLensResult& l = *p.last;
    const std::string verdict = ToString(l.record.verdict);
    if (!terminal_) {
      // Written whole in one call, in the log's format (the library's own info lines are
      // silenced during a batch unless --verbose).
      const std::string line =
          Str("lensqc: info: [", p.done, "/", p.total, "] ", l.lens_id, ": ",
              l.status == qc::LensStatus::kSkipped ? "skipped (in history), " : "", verdict,
              l.record.verdict == qc::Verdict::kError ? " (" + l.record.reason + ")" : "", "\n");
      std::fputs(line.c_str(), stderr);
      std::fflush(stderr);
      return;
    }
    constexpr int kWidth = 30;
    const int filled = p.total ? static_cast<int>(kWidth * p.done / p.total) : kWidth;
    std::ostringstream line;
    line << "\r\033[K[" << std::string(filled, '#') << std::string(kWidth - filled, '.') << "] "
         << p.done << "/" << p.total << "  " << std::fixed << std::setprecision(1)
         << p.lenses_per_minute << " lenses/min  left " << Duration(p.eta_seconds)
         << "  fail " << p.failed << ", indeterminate " << p.indeterminate;
    if (p.errors) line << ", not checkable " << p.errors;
    if (p.skipped) line << "  skipped " << p.skipped;
    std::cerr << line.str() << std::flush;
    drawn_ = true;
  }
  void Finish() {
    if (drawn_) std::cerr << "\n" << std::flush;
    drawn_ = false;
  }

 private:
  bool terminal_;
  bool drawn_ = false;
};

// The manifest's required columns, "lens_id, design, measured".
std::string ManifestFileColumnNames() {
  std::string names;
  for (const qc::ManifestFileColumn& c : qc::ManifestFileColumns())
    names += (names.empty() ? "" : ", ") + std::string(c.name);
  return names;
}

// The manifest's option columns from the options table, wrapped for the help text.
std::string ManifestOptionColumns() {
  std::string text, line;
  const std::vector<std::string> columns = qc::ManifestColumns();
  // The lens's own columns come first in the list; the help names them apart, as required.
  for (size_t i = qc::ManifestFileColumns().size(); i < columns.size(); ++i) {
    const std::string& c = columns[i];
    const std::string item = line.empty() ? c : ", " + c;
    if (line.size() + item.size() > 88) {
      text += (text.empty() ? "" : ",\n") + line;
      line = c;
    } else {
      line += item;
    }
  }
  return text + (text.empty() ? "" : ",\n") + line;
}

}  // namespace

int RunBatch(const std::vector<std::string>& argv) {
  Args args("batch",
            "Checks many lenses (see 'lensqc check') in parallel. Input: --manifest CSV with a\n"
            "header and the columns " + ManifestFileColumnNames() + " (required) and, per lens,\n" +
                ManifestOptionColumns() +
                "\n(optional; empty cells take the options below; tolerances accept 'off');\n"
                "relative paths resolve against the manifest's folder. Or --folder DIR with one\n"
                "subfolder per lens, DIR/<lens_id>/design.{step,stp,iges,igs} and\n"
                "measured.{xyz,csv,ply}.\n"
            "Each lens's outputs go to OUT/lenses/<lens_id>/; every check is a row of the\n"
            "history database. A lens already in the history with the same files (by SHA-256)\n"
            "and options is skipped unless --force, so an interrupted batch resumes where it\n"
            "stopped (Ctrl-C finishes the lenses in progress, then stops). Writes summary.csv,\n"
            "summary.json and index.html (sortable, filtered by verdict and lens id, with a\n"
            "deviation-map thumbnail per lens on one colour scale drawn above the table, when\n"
            "each lens was checked and the reason for its verdict in words).\n"
            "Exit code: 0 all pass, 1 some fail or indeterminate, 2 some could not be checked.");
  args.Option("manifest", "CSV", "manifest of the lenses")
      .Option("folder", "DIR", "folder layout instead of a manifest")
      .Option("out", "DIR", "output folder (created)")
      .Option("db", "PATH|URL",
              "history database: an SQLite file (default: OUT/history.sqlite) or "
              "postgresql://USER@HOST:PORT/DB?sslmode=... for many stations (libpq)")
      .Option("jobs", "N", "lenses checked in parallel (0: all cores)", "0")
      .Flag("force", "check again lenses found in the history")
      .Flag("reuse-older-results",
            "skip a lens whose files match its earlier check, whatever that check's lensqc "
            "version and options")
      .Flag("per-lens-scale",
            "each thumbnail on its own deviation colour scale (default: one scale for the "
            "batch, drawn in the index)")
      .Flag("common-scale", "one colour scale for all thumbnails: the default now (kept so "
                            "that older command lines still run)")
      .Option("thumbnail-px", "N", "thumbnail size", "160");
  AddCheckSettingsOptions(args);
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("out")) throw UsageError("batch needs --out DIR");
  if (args.Has("manifest") == args.Has("folder"))
    throw UsageError("batch needs exactly one of --manifest CSV and --folder DIR");

  qc::BatchOptions options;
  options.defaults = CheckSettingsFrom(args);
  options.out_dir = args.Get("out");
  if (args.Has("db")) options.db_path = args.Get("db");
  options.jobs = args.GetInt("jobs");
  options.force = args.GetFlag("force");
  options.reuse_older_results = args.GetFlag("reuse-older-results");
  if (args.GetFlag("per-lens-scale") && args.GetFlag("common-scale"))
    throw UsageError("--per-lens-scale and --common-scale contradict each other");
  options.per_lens_scale = args.GetFlag("per-lens-scale");
  options.thumbnail_px = args.GetInt("thumbnail-px");
  options.stop = &g_stop;
  options.Validate();
  // The whole manifest is read and validated before any lens runs.
  const std::vector<qc::ManifestEntry> lenses = args.Has("manifest")
                                                    ? qc::ReadManifest(args.Get("manifest"))
                                                    : qc::ReadLensFolder(args.Get("folder"));
  // No output over an input: RunBatch refuses an --out equal to or inside --folder, and any
  // output that is the manifest, the tolerance file or a lens's file.
  if (args.Has("folder")) options.lens_folder = args.Get("folder");
  if (args.Has("manifest")) options.other_inputs.push_back({args.Get("manifest"), "--manifest"});
  if (args.Has("tolerances"))
    options.other_inputs.push_back({args.Get("tolerances"), "--tolerances"});
  if (const int cores = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
      options.jobs > cores)
    LogInfo("--jobs ", options.jobs, " is more than the ", cores,
            " cores of this machine: using ", cores);
  if (options.reuse_older_results)
    LogInfo("--reuse-older-results: a lens whose files match its earlier check is skipped whatever "
            "that check's lensqc version and options");

  // Progress: a bar on a terminal, a line per lens otherwise, none with --quiet. The per-lens
  // info lines of the check itself would bury it; they are shown with --verbose only.
  const bool show_progress = LogEnabled(LogLevel::kInfo);
  const LogLevel level = GetLogLevel();
  if (level == LogLevel::kInfo) SetLogLevel(LogLevel::kWarning);
  ProgressReporter reporter(::isatty(STDERR_FILENO));
  g_stop = false;
  auto previous_int = std::signal(SIGINT, OnInterrupt);
  auto previous_term = std::signal(SIGTERM, OnInterrupt);
  qc::BatchResult b;
  try {
    b = qc::RunBatch(lenses, options, [&](const qc::BatchProgress& p) {
      if (show_progress) reporter(p);
    });
  } catch (...) {
    std::signal(SIGINT, previous_int);
    std::signal(SIGTERM, previous_term);
    reporter.Finish();
    SetLogLevel(level);
    throw;
  }
  std::signal(SIGINT, previous_int);
  std::signal(SIGTERM, previous_term);
  reporter.Finish();
  SetLogLevel(level);

  std::cout << std::fixed << std::setprecision(1) << b.lenses.size() << " lenses: " << b.pass
            << " pass, " << b.fail << " fail, " << b.indeterminate << " indeterminate, "
            << b.errors << " could not be checked";
  if (b.not_run) std::cout << ", " << b.not_run << " not run (stopped; run again to resume)";
  std::cout << "\n  this run: " << b.checked << " checked, " << b.skipped
            << " skipped (already in the history), " << b.jobs << " workers, " << b.check_seconds
            << " s";
  if (b.checked && b.check_seconds > 0)
    std::cout << ", " << 60.0 * b.checked / b.check_seconds << " lenses/min";
  std::cout << "\n";
  for (const qc::BatchLensResult& l : b.lenses)
    if (l.status != qc::LensStatus::kNotRun && l.record.verdict == qc::Verdict::kError)
      std::cout << "  " << l.lens_id << ": could not be checked: " << l.record.reason << "\n";
  std::cout << "  summary " << b.summary_csv.string() << ", " << b.summary_json.string()
            << "\n  index " << b.index_html.string() << "\n  history " << b.db_path.string()
            << "\n";
  return b.ExitCode();
}

}  // namespace lensqc::cli
