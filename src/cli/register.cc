// lensqc register: registration of two surfaces or range scans by the depth buffer (the seed
// paper's first application). Reads meshes (PLY, OBJ, STL, OFF), Stanford range-grid PLY files
// (triangulated from the grid) or point clouds (triangulated over their best-fit plane), decimates
// the moving surface into levels of detail, and writes the pose and its figures as JSON.
//
// --views FILE: JSON, either a list or {"views": [...]}, each view in FIXED's frame and length
// unit:
//   {"direction": [dx, dy, dz], "center": [x, y, z], "half_width": w}
// "direction" is where the camera looks (need not be unit), "center" the point the image is centred
// on, "half_width" half the image side (optional; 0 or absent: fit the overlap). Near and far are
// always set from both surfaces' bounds.
#include <cmath>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/commands.h"
#include "cli/common.h"
#include "cli/pose_files.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"
#include "metrology/mesh_io.h"
#include "metrology/range_grid_ply.h"
#include "metrology/simplify.h"
#include "metrology/triangulate.h"
#include "qc/json_io.h"
#include "registration/scan_registration.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"

namespace lensqc::cli {
namespace {

Mesh ReadSurface(const std::filesystem::path& path, const metrology::RangeGridOptions& grid) {
  std::string ext = path.extension().string();
  for (char& c : ext) c = char(std::tolower(static_cast<unsigned char>(c)));
  if (ext == ".ply" && metrology::IsRangeGridPly(path)) {
    metrology::RangeGridReport report;
    Mesh m = metrology::ReadRangeGridPly(path, grid, &report);
    LogInfo(path.string(), ": range grid ", report.num_cols, " x ", report.num_rows, ", ",
            report.num_vertices, " points, ", report.triangles, " triangles (",
            report.skipped_discontinuity, " left out at depth discontinuities)");
    return m;
  }
  Mesh m = metrology::ReadMesh(path);
  if (m.triangles.empty()) {
    PointSet points;
    points.points = m.vertices;
    points.source_path = path.string();
    m = metrology::Triangulate(points);
    LogInfo(path.string(), ": point cloud of ", points.size(), " points, triangulated into ",
            m.NumTriangles(), " triangles over its best-fit plane");
  } else {
    LogInfo(path.string(), ": ", m.NumVertices(), " vertices, ", m.NumTriangles(), " triangles");
  }
  return m;
}

nlohmann::json ViewJson(const registration::ScanViewSpec& v) {
  return {{"direction", {v.direction.x(), v.direction.y(), v.direction.z()}},
          {"center", {v.center.x(), v.center.y(), v.center.z()}},
          {"half_width", v.half_width}};
}

}  // namespace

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
      .Option("edge-factor", "F", "range grids: longest triangle edge in grid steps", "4");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("out")) throw UsageError("register needs --out RESULT.json");
  const Timer total;

  metrology::RangeGridOptions grid;
  grid.max_edge_factor = args.GetDouble("edge-factor");
  grid.Validate();
  const Mesh fixed = ReadSurface(args.Get("fixed"), grid);
  const Mesh moving = ReadSurface(args.Get("moving"), grid);

  registration::ScanRegistrationOptions options;
  options.pixels.clear();
  for (double p : ParseNumberList("--pixels", args.Get("pixels"))) options.pixels.push_back(int(p));
  options.trim_spacings = ParseNumberList("--trim", args.Get("trim"), options.pixels.size());
  options.max_views = args.GetInt("max-views");
  const std::vector<double> level_list =
      ParseNumberList("--levels", args.Get("levels"), options.pixels.size());
  if (args.Get("views") != "auto") options.views = ReadViews(args.Get("views"));
  options.Validate();

  std::vector<Mesh> levels;
  for (double t : level_list) {
    if (t < 0 || t != std::floor(t))
      throw UsageError("option --levels: counts must be whole numbers >= 0");
    metrology::SimplifyOptions so;
    so.target_triangles = t == 0 ? moving.NumTriangles() : size_t(t);
    levels.push_back(metrology::Simplify(moving, so));
  }

  render::EglContext context;
  render::DepthRenderer renderer(context);
  nlohmann::json result_json;
  Rigid3d initial;
  const std::string init = args.Get("init");
  registration::ScanInitialGuessResult guess;
  bool automatic = init == "auto";
  if (automatic) {
    guess = registration::GuessScanPose(renderer, fixed, levels, options);
    initial = guess.fixed_from_moving;
    LogInfo("automatic initial guess: ", guess.candidates_scored, " candidates scored, ",
            guess.candidates_refined, " refined, overlap ", guess.best_score, ", ", guess.seconds,
            " s");
  } else if (!init.empty()) {
    initial = ReadInitPose(init);
  }
  const registration::ScanRegistrationResult r =
      registration::RegisterScans(renderer, fixed, levels, initial, options);

  nlohmann::json level_json = nlohmann::json::array();
  for (const registration::ScanLevelReport& l : r.levels) {
    nlohmann::json views = nlohmann::json::array();
    for (const registration::ScanViewSpec& v : l.views) views.push_back(ViewJson(v));
    level_json.push_back({{"triangles", l.triangles},
                          {"pixels", l.pixels},
                          {"pixel_size", l.pixel_size},
                          {"trim_depth", l.trim_depth},
                          {"views", views},
                          {"evaluations", l.evaluations},
                          {"cost", l.cost},
                          {"residual_rms", l.residual_rms},
                          {"overlap_pixels", l.overlap_pixels},
                          {"trimmed_fraction", l.trimmed_fraction},
                          {"termination", l.termination},
                          {"converged", l.converged},
                          {"seconds", l.seconds},
                          {"fixed_from_moving", qc::RigidJson(l.fixed_from_moving)}});
  }
  result_json["registration"] = {{"fixed_from_moving", qc::RigidJson(r.fixed_from_moving)},
                                 {"converged", r.converged},
                                 {"termination", r.termination},
                                 {"evaluations", r.evaluations + guess.evaluations},
                                 {"seconds", total.Seconds()},
                                 {"registration_seconds", r.seconds},
                                 {"overlap_fraction", r.overlap_fraction},
                                 {"residual_rms", r.residual_rms},
                                 {"trimmed_fraction", r.trimmed_fraction},
                                 {"spacing", r.spacing},
                                 {"levels", level_json}};
  if (automatic)
    result_json["initial_guess"] = {{"fixed_from_moving", qc::RigidJson(guess.fixed_from_moving)},
                                    {"candidates_scored", guess.candidates_scored},
                                    {"candidates_refined", guess.candidates_refined},
                                    {"overlap_fraction", guess.best_score},
                                    {"evaluations", guess.evaluations},
                                    {"seconds", guess.seconds}};
  nlohmann::json level_counts = nlohmann::json::array();
  for (const Mesh& m : levels) level_counts.push_back(m.NumTriangles());
  result_json["options"] = {{"fixed", args.Get("fixed")},
                            {"moving", args.Get("moving")},
                            {"init", init.empty() ? "identity" : init},
                            {"views", args.Get("views")},
                            {"level_triangles", level_counts},
                            {"pixels", options.pixels},
                            {"trim_spacings", options.trim_spacings},
                            {"max_views", options.max_views},
                            {"edge_factor", grid.max_edge_factor},
                            {"renderer", context.Info().gl_renderer}};
  WriteJson(result_json, args.Get("out"));
  if (args.Has("aligned")) {
    Mesh aligned = moving;
    aligned.Transform(r.fixed_from_moving);
    aligned.normals.clear();
    metrology::WriteMesh(aligned, args.Get("aligned"));
  }
  std::cout << "registered " << args.Get("moving") << " to " << args.Get("fixed") << ": "
            << (r.converged ? "converged" : "NOT converged") << ", "
            << r.evaluations + guess.evaluations << " evaluations, " << total.Seconds()
            << " s, overlap " << r.overlap_fraction << ", residual RMS " << r.residual_rms << "\n";
  return r.converged ? kExitOk : kExitFail;
}

}  // namespace lensqc::cli
