// lensqc register: registration of two surfaces or range scans by the depth buffer (the seed
// paper's first application). Reads meshes (PLY, OBJ, STL, OFF), Stanford range-grid PLY files
// (triangulated from the grid) or point clouds (triangulated over their best-fit plane), decimates
// the moving surface into levels of detail, and writes the pose and its figures as JSON. The work
// is qc::RegisterScanFiles; this file only parses the options.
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
#include "cli/pose_files.h"
#include "core/errors.h"
#include "core/log.h"
#include "metrology/mesh_io.h"
#include "qc/register_scans.h"

namespace lensqc::cli {

int RunRegister(const std::vector<std::string>& argv) {
  Args args(
      "register",
      "Registers MOVING to FIXED by the depth buffer (Labsik, Sturm, Greiner): both surfaces\n"
      "rendered in automatic views over their overlap, only pixels covered by both counted,\n"
      "large depth differences trimmed, levels of detail of MOVING coarse to fine.\n"
      "Inputs: meshes (PLY, OBJ, STL, OFF), Stanford range-grid PLY, or point clouds.\n"
      "Lengths in RESULT.json are in the input files' unit.");
  args.Positional("fixed", "the fixed surface")
      .Positional("moving", "the moving surface")
      .Option("init", "FILE|auto", "start pose JSON {\"fixed_from_moving\": 4x4} or 'auto'", "")
      .Option("views", "auto|FILE", "views: automatic, or a JSON list (see the docs)", "auto")
      .Option("out", "RESULT.json", "result file")
      .Option("aligned", "OUT.ply", "write MOVING transformed into FIXED's frame")
      .Option("levels", "T,T,..", "triangles of MOVING's levels of detail, coarse to fine; 0: full",
              "3000,10000,30000,0")
      .Option("pixels", "P,P,..", "viewport per level (longer side)", "96,160,256,512")
      .Option("trim", "S,S,..", "trim depth per level in sampling steps", "12,6,4,2")
      .Option("max-views", "N", "automatic views at most", "4")
      .Option("edge-factor", "F", "range grids: longest triangle edge in grid steps", "4")
      .Option("min-overlap", "F",
              "a result with less of MOVING on FIXED is implausible (exit 1), in (0, 1]", "0.25")
      .Option("max-residual-spacings", "K",
              "a result whose residual RMS exceeds K sampling spacings is implausible (exit 1)",
              "0.75");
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
  reg.pixels.clear();
  for (double p : ParseNumberList("--pixels", args.Get("pixels"))) reg.pixels.push_back(int(p));
  reg.trim_spacings = ParseNumberList("--trim", args.Get("trim"), reg.pixels.size());
  reg.max_views = args.GetInt("max-views");
  o.level_triangles.clear();
  for (double t : ParseNumberList("--levels", args.Get("levels"), reg.pixels.size())) {
    if (t < 0 || t != std::floor(t))
      throw UsageError("option --levels: counts must be whole numbers >= 0");
    o.level_triangles.push_back(size_t(t));
  }
  o.views_description = args.Get("views");
  if (o.views_description != "auto") reg.views = ReadViews(o.views_description);
  const std::string init = args.Get("init");
  o.automatic_initial_guess = init == "auto";
  if (!init.empty()) o.init_description = init;
  if (!init.empty() && !o.automatic_initial_guess) o.initial_fixed_from_moving = ReadInitPose(init);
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
