// lensqc register: registration of two surfaces or range scans by the depth buffer (the seed
// paper's first application). Reads meshes (PLY, OBJ, STL, OFF), Stanford range-grid PLY files
// (triangulated from the grid) or point clouds (triangulated over their best-fit plane), and
// writes the pose and its figures as JSON. The work is qc::RegisterScanFiles; this file only
// parses the options.
//
// --views FILE: JSON, either a list or {"views": [...]}, each view in FIXED's frame and length
// unit:
//   {"direction": [dx, dy, dz], "center": [x, y, z], "half_width": w}
// "direction" is where the camera looks (need not be unit), "center" the point the image is centred
// on, "half_width" half the image side (optional; 0 or absent: fit the overlap). Near and far are
// always set from both surfaces' bounds.
#include <cmath>
#include <iostream>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/errors.h"
#include "core/log.h"
#include "metrology/mesh_io.h"
#include "qc/check/register_scans.h"

namespace lensqc::cli {
namespace {

// The levels' trims and sample counts as the options --trim and --samples write them ("8,2").
std::string LevelList(const qc::RegisterScansOptions& o, bool trims) {
  std::string list;
  for (const auto& level : o.registration.levels) {
    if (!list.empty()) list += ",";
    list += trims ? Str(level.trim_spacings) : Str(level.max_samples);
  }
  return list;
}

}  // namespace

int RunRegister(const std::vector<std::string>& argv) {
  Args args(
      "register",
      "Registers MOVING to FIXED by the depth buffer (Labsik, Sturm, Greiner): FIXED rendered\n"
      "once in automatic views over their overlap, MOVING's visible triangle centroids looked up\n"
      "in those depth images, large depth differences trimmed; coarse levels searched by BOBYQA,\n"
      "the finest refined by Gauss-Newton.\n"
      "Inputs: meshes (PLY, OBJ, STL, OFF), Stanford range-grid PLY, or point clouds.\n"
      "Lengths in RESULT.json are in the input files' unit.");
  // The defaults shown (and so used when an option is not given) are RegisterScansOptions'.
  const qc::RegisterScansOptions defaults;
  args.Positional("fixed", "the fixed surface")
      .Positional("moving", "the moving surface")
      .Option("init", "FILE|auto", "start pose JSON {\"fixed_from_moving\": 4x4} or 'auto'", "")
      .Option("views", "auto|FILE", "views: automatic, or a JSON list (see the docs)", "auto")
      .Option("out", "RESULT.json", "result file")
      .Option("aligned", "OUT.ply", "write MOVING transformed into FIXED's frame")
      .Option("trim", "S,S,..", "trim depth per level, coarse to fine, in sampling steps",
              LevelList(defaults, true))
      .Option("samples", "N,N,..", "samples of MOVING looked up per level at most",
              LevelList(defaults, false))
      .Option("pixels", "P", "depth images' longer side", Str(defaults.registration.pixels))
      .Option("max-views", "N", "automatic views at most", Str(defaults.registration.max_views))
      .Option("edge-factor", "F", "range grids: longest triangle edge in grid steps",
              Str(defaults.grid.max_edge_factor))
      .Option("min-overlap", "F",
              "a result with less of MOVING on FIXED is implausible (exit 1), in (0, 1]",
              Str(defaults.min_overlap_fraction))
      .Option("max-residual-spacings", "K",
              "a result whose residual RMS exceeds K sampling spacings is implausible (exit 1)",
              Str(defaults.max_residual_spacings));
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("out")) throw UsageError("register needs --out RESULT.json");

  qc::RegisterScansOptions o;
  o.fixed_path = args.Get("fixed");
  o.moving_path = args.Get("moving");
  o.grid.max_edge_factor = args.GetDouble("edge-factor");
  o.grid.Validate();
  o.min_overlap_fraction = args.GetDouble("min-overlap");
  o.max_residual_spacings = args.GetDouble("max-residual-spacings");
  registration::ScanRegistrationOptions& reg = o.registration;
  reg.pixels = args.GetInt("pixels");
  reg.max_views = args.GetInt("max-views");
  const std::vector<double> trims = ParseNumberList("trim", args.Get("trim"));
  const std::vector<double> samples = ParseNumberList("samples", args.Get("samples"), trims.size());
  reg.levels.clear();
  for (size_t k = 0; k < trims.size(); ++k) {
    if (samples[k] < 100 || samples[k] > 1e9 || samples[k] != std::floor(samples[k]))
      throw UsageError("option --samples: counts must be whole numbers from 100");
    reg.levels.push_back({trims[k], int(samples[k])});
  }
  o.views_description = args.Get("views");
  if (o.views_description != "auto") reg.views = qc::ReadViews(o.views_description);
  const std::string init = args.Get("init");
  o.automatic_initial_guess = init == "auto";
  if (!init.empty()) o.init_description = init;
  if (!init.empty() && !o.automatic_initial_guess) o.initial_fixed_from_moving = qc::ReadInitPose(init);
  o.Validate();

  const qc::RegisterScansResult result = qc::RegisterScanFiles(o);
  WriteJson(qc::RegisterScansJson(result, o), args.Get("out"));
  if (args.Has("aligned")) metrology::WriteMesh(qc::AlignedMovingMesh(result), args.Get("aligned"));
  const registration::ScanRegistrationResult& r = result.registration;
  std::cout << "registered " << args.Get("moving") << " to " << args.Get("fixed") << ": "
            << (!r.converged ? "NOT converged" : result.plausible ? "converged" : "IMPLAUSIBLE")
            << ", " << r.evaluations + (result.guess ? result.guess->evaluations : 0)
            << " evaluations, " << result.seconds << " s, overlap " << r.overlap_fraction
            << ", residual RMS " << r.residual_rms << " (the files' length unit; "
            << (r.spacing > 0 ? r.residual_rms / r.spacing : 0.0) << " sampling spacings of "
            << r.spacing << ")\n";
  if (!result.plausible) LogWarning("the registration is implausible: ", result.implausible_reason);
  return r.converged && result.plausible ? kExitOk : kExitFail;
}

}  // namespace lensqc::cli
