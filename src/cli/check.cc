// lensqc check: one lens against its design; report.png, result.json and deviations.csv.
#include <iomanip>
#include <iostream>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/atomic_file.h"
#include "core/log.h"
#include "metrology/point_set_io.h"
#include "qc/check.h"
#include "qc/check_output.h"

namespace lensqc::cli {

namespace {
double LimitOption(const Args& args, const std::string& name, double fallback) {
  if (!args.Has(name)) return fallback;
  if (args.Get(name) == "off") return qc::kUnset;
  const double v = args.GetDouble(name);
  if (!(v > 0)) throw UsageError("option --" + name + " must be positive or 'off'");
  return v;
}
}  // namespace

void AddCheckSettingsOptions(Args& args) {
  args.Option("face", "K", "force design face K (0-based) instead of the selection rule")
      .Option("probe-radius", "MM", "probe ball radius (0: the points are surface points)", "0")
      .Option("units", "U", "unit of the measured coordinates: um, mm or m", "mm")
      .Option("index", "N", "refractive index for surface power", "1.5")
      .Option("aperture-mm", "D", "clear aperture diameter about the design axis (0: all points)", "0")
      .Option("pv-um", "L", "PV tolerance ('off' disables)", "10")
      .Option("rms-um", "L", "RMS tolerance ('off' disables)", "2")
      .Option("sphere-dpt", "L", "mean sphere deviation tolerance ('off' disables)", "0.25")
      .Option("cylinder-dpt", "L", "cylinder deviation tolerance ('off' disables)", "0.25")
      .Option("tolerances", "FILE", "JSON tolerance file (its values override the options above)")
      .Option("uncertainty-um", "U", "expanded uncertainty for PV and RMS (default: estimated)")
      .Option("outlier-sigmas", "K",
              "outlier rule: |d - median of its 8 neighbours| > K robust sigmas (and > 1 um)", "5")
      .Flag("no-depth-stage", "skip the depth-buffer registration stage (exact refinement only)");
}

qc::CheckOptions CheckSettingsFrom(const Args& args) {
  qc::CheckOptions o;
  if (args.Has("face")) o.face = args.GetInt("face");
  o.probe_radius_mm = args.GetDouble("probe-radius");
  o.units = metrology::ParseLengthUnit(args.Get("units"));
  o.refractive_index = args.GetDouble("index");
  o.aperture_mm = args.GetDouble("aperture-mm");
  o.tolerances.pv_um = LimitOption(args, "pv-um", o.tolerances.pv_um);
  o.tolerances.rms_um = LimitOption(args, "rms-um", o.tolerances.rms_um);
  o.tolerances.mean_sphere_dpt = LimitOption(args, "sphere-dpt", o.tolerances.mean_sphere_dpt);
  o.tolerances.cylinder_dpt = LimitOption(args, "cylinder-dpt", o.tolerances.cylinder_dpt);
  if (args.Has("tolerances")) {
    const qc::ToleranceFile t = qc::ReadToleranceFile(args.Get("tolerances"), o.tolerances);
    o.tolerances = t.tolerances;
    if (std::isfinite(t.uncertainty_um)) o.uncertainty_um = t.uncertainty_um;
    if (std::isfinite(t.power_uncertainty_dpt)) o.power_uncertainty_dpt = t.power_uncertainty_dpt;
  }
  if (args.Has("uncertainty-um")) o.uncertainty_um = args.GetDouble("uncertainty-um");
  o.outlier_sigmas = args.GetDouble("outlier-sigmas");
  o.depth_buffer_stage = !args.GetFlag("no-depth-stage");
  return o;
}

namespace {

void AddCheckOptions(Args& args) {
  args.Option("design", "FILE", "STEP or IGES design")
      .Option("measured", "FILE", "measured points (.xyz, .csv, .ply)")
      .Option("lens-id", "ID", "lens identifier for the report (default: measurement name)");
  AddCheckSettingsOptions(args);
}

qc::CheckOptions CheckOptionsFrom(const Args& args) {
  if (!args.Has("design") || !args.Has("measured"))
    throw UsageError("check needs --design FILE and --measured FILE");
  qc::CheckOptions o = CheckSettingsFrom(args);
  o.design_path = args.Get("design");
  o.measured_path = args.Get("measured");
  o.lens_id = args.Get("lens-id");
  o.Validate();
  return o;
}

}  // namespace

int RunCheck(const std::vector<std::string>& argv) {
  Args args("check",
            "Checks one lens: registers the measurement to the design (depth buffer, then exact\n"
            "refinement), computes the deviation of every probe-compensated point from the exact\n"
            "design surface, statistics, form and power deviation, and a verdict with guard bands.\n"
            "Writes report.png, result.json and deviations.csv into --out.\n"
            "Exit code: 0 pass, 1 fail or indeterminate, 2 the lens could not be checked.");
  AddCheckOptions(args);
  args.Option("out", "DIR", "output folder (created)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("out")) throw UsageError("check needs --out DIR");
  const qc::CheckOptions options = CheckOptionsFrom(args);
  // No output may replace an input (a measurement named deviations.csv inside --out): refused
  // before the check runs, by file identity (hard and symbolic links included).
  std::vector<NamedInput> inputs = {{options.design_path, "--design"},
                                    {options.measured_path, "--measured"}};
  if (args.Has("tolerances")) inputs.push_back({args.Get("tolerances"), "--tolerances"});
  RefuseOutputsOverInputs(qc::CheckOutputPaths(args.Get("out")), inputs);
  const qc::CheckResult r = qc::RunCheck(options);
  qc::WriteCheckOutputs(r, args.Get("out"));
  if (r.verdict == qc::Verdict::kError) {
    LogError(r.reason);
    return qc::ExitCode(r);
  }
  std::cout << std::fixed << std::setprecision(3) << r.lens_id << ": " << qc::ToString(r.verdict)
            << "  RMS " << r.deviation.rms_um << " um, PV " << r.deviation.pv_um << " um, "
            << r.outliers << " outliers, mean sphere dev. P95 " << r.power.mean_sphere_p95_abs_dpt
            << " D, cylinder dev. P95 " << r.power.cylinder_p95_abs_dpt << " D, " << r.seconds
            << " s\n  " << r.reason << "\n  outputs in " << args.Get("out") << "\n";
  return qc::ExitCode(r);
}

}  // namespace lensqc::cli
