// lensqc check: one lens against its design; report.png/.pdf, result.json and deviations.csv.
#include <cstdlib>
#include <iomanip>
#include <iostream>
#include <optional>
#include <tuple>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/input_file.h"
#include "core/process_heap.h"
#include "core/sag_grid.h"
#include "core/log.h"
#include "core/progress.h"
#include "metrology/point_set_io.h"
#include "qc/check/check.h"
#include "qc/check/check_output.h"
#include "qc/check/correction.h"
#include "qc/check/memory_estimate.h"
#include "qc/check/options.h"
#include "qc/check/tessellation_cache.h"

namespace lensqc::cli {

// The flags come from the options table (qc/check/options.h): one per row offered on the command line,
// with the table's old names as aliases and its range and default in the help.
void AddCheckSettingsOptions(Args& args) {
  const qc::CheckOptions defaults;
  args.Option("options", "FILE",
              "start from the options of an earlier result.json (or a JSON object of options by "
              "name); the files and options below override it");
  std::string keys;  // from the table, so the help names every key the file takes
  for (const qc::OptionSpec& o : qc::CheckOptionTable())
    if (o.places & qc::kToleranceFile) keys += (keys.empty() ? "" : ", ") + std::string(o.name);
  args.Option("tolerances", "FILE",
              "JSON tolerance file (" + keys +
                  "; null disables a limit or estimates an uncertainty); options given here "
                  "override it");
  for (const qc::OptionSpec& o : qc::CheckOptionTable()) {
    if (!(o.places & qc::kCommandLine)) continue;
    const std::string flag = o.Flag().substr(2);
    if (o.IsFlag()) {
      const bool on = qc::OptionToText(defaults, o) == "true";
      args.Flag(flag, (on ? "turn off the " : "turn on the ") + std::string(o.doc));
    } else {
      args.Option(flag, std::string(o.value_name),
                  std::string(o.doc) + "; " + qc::OptionRule(o), qc::OptionToText(defaults, o));
    }
    for (std::string_view alias : o.aliases) args.Alias(std::string(alias), flag);
  }
  const std::filesystem::path cache = qc::DefaultTessellationCacheDir();
  args.Option("cache-dir", "DIR",
              "folder where design tessellations are kept between runs, keyed by the design "
              "file's SHA-256 (a station's next lens of a design does not tessellate it again)",
              cache.empty() ? std::string("none: $XDG_CACHE_HOME and $HOME unset") : cache.string());
  args.Flag("no-cache", "neither read nor write the tessellation cache folder");
}

qc::CheckOptions CheckSettingsFrom(const Args& args) {
  qc::CheckOptions o;
  // The job file first: --options, the tolerance file and the flags override what it sets.
  if (args.Has("job-file"))
    qc::ApplyJobFile(args.Get("job-file"), args.Has("eye") ? qc::EyeLetter(args.Get("eye")) : 0, o);
  if (args.Has("options")) o = qc::ReadOptionsFile(args.Get("options"), o);
  if (args.Has("tolerances")) qc::ApplyToleranceFile(args.Get("tolerances"), o);
  for (const qc::OptionSpec& spec : qc::CheckOptionTable()) {
    if (!(spec.places & qc::kCommandLine)) continue;
    const std::string flag = spec.Flag().substr(2);
    if (!args.Has(flag)) continue;
    if (spec.IsFlag())
      qc::SetOptionFromText(o, spec, flag.rfind("no-", 0) == 0 ? "false" : "true", args.Typed(flag));
    else
      qc::SetOptionFromText(o, spec, args.Get(flag), args.Typed(flag));
  }
  if (args.GetFlag("no-cache")) o.tessellation_cache_dir.clear();
  else if (args.Has("cache-dir")) o.tessellation_cache_dir = args.Get("cache-dir");
  else o.tessellation_cache_dir = qc::DefaultTessellationCacheDir();
  return o;
}

namespace {

void AddCheckOptions(Args& args) {
  args.Option("design", "FILE", "STEP, IGES or SDF (sag grid) design")
      .Option("measured", "FILE", "measured points (.xyz, .csv, .ply)")
      .Option("lens-id", "ID", "lens identifier for the report (default: measurement name)");
  AddCheckSettingsOptions(args);
}

qc::CheckOptions CheckOptionsFrom(const Args& args) {
  qc::CheckOptions o = CheckSettingsFrom(args);
  if (args.Has("design")) o.design_path = args.Get("design");
  if (args.Has("measured")) o.measured_path = args.Get("measured");
  if (args.Has("lens-id")) o.lens_id = args.Get("lens-id");
  // An options file (an earlier result.json) may name the inputs; otherwise both are needed.
  if (o.design_path.empty() || o.measured_path.empty())
    throw UsageError("check needs --design FILE and --measured FILE");
  // A file that the options file names is traced to it: "no such file" alone would send the
  // user looking for a --design they never gave.
  for (const auto& [flag, what, path] :
       {std::tuple{"design", "design", o.design_path}, {"measured", "measurement", o.measured_path}})
    if (args.Has("options") && !args.Has(flag)) {
      try {
        RequireInputFile(path);
      } catch (const IoError& e) {
        throw IoError(Str(e.what(), " (the ", what, " that --options ", args.Get("options"),
                          " names; give --", flag, " to override it)"));
      }
    }
  o.Validate();
  return o;
}

// The inputs of a check with their kinds (InputKind: what a message calls them, how large one
// may be).
struct CheckInput {
  NamedInput named;
  InputKind kind;
};

std::vector<CheckInput> CheckInputsOf(const Args& args, const qc::CheckOptions& o) {
  std::vector<CheckInput> inputs = {{{o.design_path, "--design"}, input_kind::kDesign},
                                    {{o.measured_path, "--measured"}, input_kind::kPoints}};
  if (args.Has("options")) inputs.push_back({{args.Get("options"), "--options"}, input_kind::kOptions});
  if (args.Has("tolerances"))
    inputs.push_back({{args.Get("tolerances"), "--tolerances"}, input_kind::kTolerances});
  if (!o.reference_points_path.empty())
    inputs.push_back({{o.reference_points_path, "--reference-points"}, input_kind::kReferencePoints});
  if (!o.fixture_path.empty()) inputs.push_back({{o.fixture_path, "--fixture"}, input_kind::kFixture});
  if (!o.other_design_path.empty())
    inputs.push_back({{o.other_design_path, "--other-design"}, input_kind::kDesign});
  return inputs;
}

// Refuses, before the work, an input that is a named pipe or a device (a reader would block on
// it or never reach its end) or larger than its kind may be. A missing or unreadable file is left
// to the check, which reports it in result.json.
void RequireReadableInputs(const std::vector<CheckInput>& inputs) {
  for (const CheckInput& in : inputs) {
    std::error_code ec;
    if (!std::filesystem::exists(in.named.path, ec) ||
        std::filesystem::is_directory(in.named.path, ec))
      continue;
    try {
      RequireInputFile(in.named.path, in.kind);
    } catch (const IoError& e) {
      throw IoError(in.named.given_as + " " + e.what());
    }
  }
}

// Every output is a file of its own, none replaces an input (a measurement named deviations.csv
// inside --out), and each can be written: all refused before the check runs, so that a run that
// fails leaves nothing that looks like a result. Creates --out.
void RequireOutputs(const Args& args,
                    const std::filesystem::path& out,
                    const std::vector<CheckInput>& inputs) {
  std::vector<NamedOutput> folder_files, others, outputs;
  for (const std::filesystem::path& p : qc::CheckOutputPaths(out))
    folder_files.push_back({p, "--out's " + p.filename().string()});
  if (args.Has("correction-out")) {
    // Inside --out it is tried once that folder is made.
    const NamedOutput c{args.Get("correction-out"), "--correction-out"};
    const std::filesystem::path folder = c.path.parent_path().empty() ? "." : c.path.parent_path();
    (SameFile(folder, out) ? folder_files : others).push_back(c);
  }
  outputs = folder_files;
  outputs.insert(outputs.end(), others.begin(), others.end());
  std::vector<NamedInput> named_inputs;
  std::vector<std::filesystem::path> output_paths;
  for (const CheckInput& in : inputs) named_inputs.push_back(in.named);
  for (const NamedOutput& o : outputs) output_paths.push_back(o.path);
  RefuseOutputsOverInputs(output_paths, named_inputs);
  RequireDistinctOutputs(outputs);
  RequireWritableOutputs(others);  // before --out is created: a refused run makes no folder
  EnsureDirectory(out);
  RequireWritableOutputs(folder_files);
}

}  // namespace

int RunCheck(const std::vector<std::string>& argv) {
  Args args("check",
            "Checks one lens: registers the measurement to the design (depth buffer, then exact\n"
            "refinement), computes the deviation of every probe-compensated point from the exact\n"
            "design surface, statistics, form and power deviation, and a verdict with guard bands.\n"
            "Writes report.png, report.pdf, result.json and deviations.csv (or deviations.ply,\n"
            "--deviations-format) into --out.\n"
            "Exit code: 0 pass, 1 fail or indeterminate, 2 the lens could not be checked.");
  AddCheckOptions(args);
  args.Option("out", "DIR", "output folder (created)");
  args.Option("correction-out", "FILE.sdf",
              "also write a correction surface for the generator: the design's sag minus the "
              "deviation's Zernike series, a DCS sag grid (0.5 mm) over the design's square, '?' "
              "where nothing was measured; only for a verdict on a sufficiently covered lens "
              "(else none, and an earlier file there is removed)");
  args.Flag("progress",
            "print a progress line on stderr (stage, points read, elapsed) for a check longer "
            "than 2 s (on by itself when stderr is a terminal)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("out")) throw UsageError("check needs --out DIR");
  const qc::CheckOptions options = CheckOptionsFrom(args);
  const std::filesystem::path out = args.Get("out");
  const std::vector<CheckInput> inputs = CheckInputsOf(args, options);
  RequireReadableInputs(inputs);
  // Before any output: a refused file leaves no folder (RunCheck holds it to the limit too, for
  // a batch's lenses; the file's count is kept, so it is counted once).
  qc::RequireMemoryWithin(options.measured_path, options.max_memory_mb, options.deviations_format);
  // A scanner's check (a file of 32 MB and more, some 0.7 M points) touches gigabytes: the heap's
  // huge-page range is made as large as the check is expected to need (core/process_heap.h).
  std::error_code size_ec;
  if (std::filesystem::file_size(options.measured_path, size_ec) >= (size_t{32} << 20) && !size_ec)
    LogDebug("heap: ",
             GrowHugePageHeap(static_cast<size_t>(
                 (options.max_memory_mb > 0  // counted above
                      ? qc::EstimateCheckMemory(options.measured_path, options.deviations_format)
                      : qc::SampledCheckMemoryEstimate(options.measured_path,
                                                       options.deviations_format))
                     .estimate_mb *
                 1048576.0)) >> 20,
             " MiB advised for huge pages");
  RequireOutputs(args, out, inputs);
  std::optional<ProgressLine> progress;
  // Tests shorten the 2 s a check runs before the line appears.
  const char* after = std::getenv("LENSQC_TEST_PROGRESS_AFTER_S");
  if (args.GetFlag("progress") || StderrIsTerminal()) progress.emplace(after ? std::atof(after) : 2.0);
  const qc::CheckResult r = qc::RunCheck(options);
  std::optional<qc::CorrectionFile> correction;
  if (args.Has("correction-out")) {
    correction = qc::MakeCorrectionFile(r, args.Get("correction-out"));
    if (!correction->text && r.verdict != qc::Verdict::kError)
      LogWarning("--correction-out ", correction->path.string(),
                 ": no correction surface written: ", correction->note);
  }
  ProgressStage("writing the outputs");
  qc::WriteCheckOutputs(r, out, correction ? &*correction : nullptr);
  progress.reset();  // its last line ends before the summary
  if (r.verdict == qc::Verdict::kError) {
    LogError(r.reason);
    return qc::ExitCode(r);
  }
  if (correction && correction->text) {
    const qc::CorrectionGrid& c = correction->grid;
    LogInfo("correction surface ", correction->path.string(), ": ", c.known_nodes, " nodes, ",
            c.outside_radius_nodes + c.unmeasured_nodes,
            " beyond the measured area ('?'), largest correction ", c.max_abs_correction_um,
            " um");
  }
  std::cout << std::fixed << std::setprecision(3) << r.lens_id << ": " << ToString(r.verdict)
            << "  RMS " << r.deviation.rms_um << " um, PV " << r.deviation.pv_um << " um, "
            << r.outliers << " outliers, mean sphere dev. P95 " << r.power.stats.mean_sphere.p95_abs_dpt
            << " D, cylinder dev. P95 " << r.power.stats.cylinder.p95_abs_dpt << " D, " << r.seconds
            << " s\n";
  // The reason in the report header's and the batch index's words (criterion names and units).
  for (const std::string& line : qc::ReasonInWords(r)) std::cout << "  " << line << "\n";
  std::cout << "  outputs in " << args.Get("out") << "\n";
  return qc::ExitCode(r);
}

}  // namespace lensqc::cli
