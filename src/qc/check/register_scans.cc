#include "qc/check/register_scans.h"

#include <cmath>

#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "core/timer.h"
#include "metrology/mesh_io.h"
#include "metrology/triangulate.h"
#include "qc/lens/json_io.h"
#include "render/render_session.h"

namespace lensqc::qc {
namespace {

Mesh ReadSurface(const std::filesystem::path& path, const metrology::RangeGridOptions& grid) {
  if (AsciiLower(path.extension().string()) == ".ply" && metrology::IsRangeGridPly(path)) {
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

nlohmann::json LevelJson(const registration::ScanLevelReport& l) {
  return {{"trim_depth", l.trim_depth},
          {"samples", l.samples},
          {"evaluations", l.evaluations},
          {"cost", l.cost},
          {"residual_rms", l.residual_rms},
          {"overlap_samples", l.overlap_samples},
          {"trimmed_fraction", l.trimmed_fraction},
          {"termination", l.termination},
          {"converged", l.converged},
          {"seconds", l.seconds},
          {"fixed_from_moving", RigidJson(l.fixed_from_moving)}};
}

}  // namespace

Rigid3d ReadInitPose(const std::filesystem::path& path) {
  nlohmann::json j = qc::ReadJsonFile(path);
  if (!j.contains("fixed_from_moving") && j.contains("registration"))
    j = j["registration"];  // a previous RESULT.json can seed the next run
  if (!j.contains("fixed_from_moving") || !j["fixed_from_moving"].is_array() ||
      j["fixed_from_moving"].size() != 4)
    throw InvalidInputError(path.string() + ": expected {\"fixed_from_moving\": 4x4 row-major}");
  Mat4 m;
  for (int r = 0; r < 4; ++r) {
    const nlohmann::json& row = j["fixed_from_moving"][r];
    if (!row.is_array() || row.size() != 4)
      throw InvalidInputError(
          Str(path.string(), ": fixed_from_moving row ", r, " needs 4 numbers"));
    for (int c = 0; c < 4; ++c) {
      if (!row[c].is_number())
        throw InvalidInputError(
            Str(path.string(), ": fixed_from_moving[", r, "][", c, "] is not a number"));
      m(r, c) = row[c].get<double>();
      if (!std::isfinite(m(r, c)))  // JSON has no inf, but 1e999 parses to it
        throw InvalidInputError(
            Str(path.string(), ": fixed_from_moving[", r, "][", c, "] is not finite"));
    }
  }
  return Rigid3d::FromMatrix4(m, path.string() + ": fixed_from_moving", 1e-5);
}

std::vector<registration::ScanViewSpec> ReadViews(const std::filesystem::path& path) {
  nlohmann::json j = qc::ReadJsonFile(path);
  if (j.is_object() && j.contains("views")) j = j["views"];
  if (!j.is_array() || j.empty())
    throw InvalidInputError(path.string() + ": expected a non-empty list of views");
  auto vec3 = [&](const nlohmann::json& v, const std::string& what) {
    if (!v.is_array() || v.size() != 3 || !v[0].is_number() || !v[1].is_number() ||
        !v[2].is_number())
      throw InvalidInputError(path.string() + ": " + what + " must be 3 numbers");
    return Vec3(v[0].get<double>(), v[1].get<double>(), v[2].get<double>());
  };
  std::vector<registration::ScanViewSpec> views;
  for (size_t i = 0; i < j.size(); ++i) {
    const nlohmann::json& v = j[i];
    const std::string where = Str("view ", i);
    if (!v.is_object() || !v.contains("direction") || !v.contains("center"))
      throw InvalidInputError(path.string() + ": " + where + " needs \"direction\" and \"center\"");
    registration::ScanViewSpec s;
    s.direction = vec3(v["direction"], where + " direction");
    s.center = vec3(v["center"], where + " center");
    if (v.contains("half_width")) {
      if (!v["half_width"].is_number())
        throw InvalidInputError(path.string() + ": " + where + " half_width is not a number");
      s.half_width = v["half_width"].get<double>();
    }
    if (!s.direction.allFinite() || !s.center.allFinite() || s.direction.norm() == 0 ||
        !(s.half_width >= 0) || !std::isfinite(s.half_width))
      throw InvalidInputError(path.string() + ": " + where +
                              ": direction must be finite and non-zero, center finite and "
                              "half_width finite and >= 0");
    views.push_back(s);
  }
  return views;
}

void RegisterScansOptions::Validate() const {
  registration.Validate();
  grid.Validate();
  if (!(min_overlap_fraction > 0 && min_overlap_fraction <= 1))
    throw InvalidInputError(Str("--min-overlap must be in (0, 1], got ", min_overlap_fraction));
  if (!(max_residual_spacings > 0 && std::isfinite(max_residual_spacings)))
    throw InvalidInputError(
        Str("--max-residual-spacings must be > 0, got ", max_residual_spacings));
}

std::string ImplausibleReason(const registration::ScanRegistrationResult& r,
                              const RegisterScansOptions& options) {
  if (!(r.overlap_fraction >= options.min_overlap_fraction))
    return Str("only ", Fixed(100 * r.overlap_fraction, 1), " % of the moving surface lies on the fixed one (",
               "at least ", Fixed(100 * options.min_overlap_fraction, 1), " % expected)");
  const double spacings = r.spacing > 0 ? r.residual_rms / r.spacing : INFINITY;
  if (!(spacings <= options.max_residual_spacings))
    return Str("the residual RMS is ", Fixed(spacings, 2), " sampling spacings (at most ",
               Fixed(options.max_residual_spacings, 2), " expected)");
  return "";
}

RegisterScansResult RegisterScanFiles(const RegisterScansOptions& options) {
  options.Validate();
  const Timer total;
  RegisterScansResult r;
  r.fixed = ReadSurface(options.fixed_path, options.grid);
  r.moving = ReadSurface(options.moving_path, options.grid);

  render::RenderSession session;
  render::DepthRenderer& renderer = session.Renderer();
  r.gl_renderer = session.Context().Info().gl_renderer;
  Rigid3d initial = options.initial_fixed_from_moving;
  if (options.automatic_initial_guess) {
    LogInfo("automatic initial guess: scoring rotations of the principal axes, then refining the ",
            "best few on the coarse levels ...");
    r.guess = registration::GuessScanPose(renderer, r.fixed, r.moving, options.registration);
    initial = r.guess->fixed_from_moving;
    LogInfo("automatic initial guess: ", r.guess->candidates_scored, " candidates scored, ",
            r.guess->candidates_refined, " refined, overlap ", r.guess->best_score, ", ",
            r.guess->seconds, " s");
  }
  LogInfo("registering on ", options.registration.levels.size(), " levels ...");
  r.registration =
      registration::RegisterScans(renderer, r.fixed, r.moving, initial, options.registration);
  r.implausible_reason = ImplausibleReason(r.registration, options);
  r.plausible = r.implausible_reason.empty();
  r.seconds = total.Seconds();
  return r;
}

nlohmann::json RegisterScansJson(const RegisterScansResult& result,
                                 const RegisterScansOptions& options) {
  const registration::ScanRegistrationResult& r = result.registration;
  const int guess_evaluations = result.guess ? result.guess->evaluations : 0;
  nlohmann::json level_json = nlohmann::json::array();
  for (const registration::ScanLevelReport& l : r.levels) level_json.push_back(LevelJson(l));
  nlohmann::json views = nlohmann::json::array();
  for (const registration::ScanViewSpec& v : r.views) views.push_back(ViewJson(v));
  nlohmann::json j;
  j["registration"] = {{"fixed_from_moving", RigidJson(r.fixed_from_moving)},
                       {"converged", r.converged},
                       {"termination", r.termination},
                       {"evaluations", r.evaluations + guess_evaluations},
                       {"seconds", result.seconds},
                       {"registration_seconds", r.seconds},
                       {"overlap_fraction", r.overlap_fraction},
                       {"plausible", result.plausible},
                       {"implausible_reason", result.implausible_reason},
                       {"residual_rms", r.residual_rms},
                       {"trimmed_fraction", r.trimmed_fraction},
                       {"spacing", r.spacing},
                       {"views", views},
                       {"pixel_size", r.pixel_size},
                       {"levels", level_json}};
  if (result.guess)
    j["initial_guess"] = {{"fixed_from_moving", RigidJson(result.guess->fixed_from_moving)},
                          {"candidates_scored", result.guess->candidates_scored},
                          {"candidates_refined", result.guess->candidates_refined},
                          {"overlap_fraction", result.guess->best_score},
                          {"evaluations", result.guess->evaluations},
                          {"seconds", result.guess->seconds}};
  nlohmann::json trims = nlohmann::json::array(), samples = nlohmann::json::array();
  for (const registration::ScanLevel& l : options.registration.levels) {
    trims.push_back(l.trim_spacings);
    samples.push_back(l.max_samples);
  }
  j["options"] = {{"fixed", options.fixed_path.string()},
                  {"moving", options.moving_path.string()},
                  {"init", options.init_description},
                  {"views", options.views_description},
                  {"pixels", options.registration.pixels},
                  {"trim_spacings", trims},
                  {"max_samples", samples},
                  {"max_views", options.registration.max_views},
                  {"edge_factor", options.grid.max_edge_factor},
                  {"min_overlap", options.min_overlap_fraction},
                  {"max_residual_spacings", options.max_residual_spacings},
                  {"renderer", result.gl_renderer}};
  return j;
}

Mesh AlignedMovingMesh(const RegisterScansResult& result) {
  Mesh aligned = result.moving;
  aligned.Transform(result.registration.fixed_from_moving);
  aligned.normals.clear();
  return aligned;
}

}  // namespace lensqc::qc
