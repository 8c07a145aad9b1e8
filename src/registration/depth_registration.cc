#include "registration/depth_registration.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/errors.h"
#include "core/log.h"
#include "core/tessellation.h"
#include "core/timer.h"
#include "registration/thinning.h"
#include "render/depth_renderer.h"
#include "render/software_depth.h"
#include "render/view.h"

namespace lensqc::registration {
namespace {

// The point-lookup functional on one fixed depth image.
struct LookupFunctional {
  const render::View* view;
  const render::DepthImage* image;
  const std::vector<Vec3>* points;
  double min_overlap_fraction;
  double trim_fraction;
  mutable std::vector<double> squares;

  struct Value {
    double cost = std::numeric_limits<double>::infinity();  // penalised mean square, mm^2
    double mean_square = 0;                                 // unpenalised, mm^2
    double overlap_fraction = 0;
  };

  Value Evaluate(const Rigid3d& design_from_measurement) const {
    squares.clear();
    // The stage's views are orthographic (OrthographicViewAlong).
    const render::OrthographicMap to_pixels(*view, design_from_measurement);
    for (const Vec3& p : *points) {
      const Vec3 q = to_pixels(p);  // (px, py, eye depth)
      const std::optional<double> fixed = image->SampleBilinear(q.x(), q.y());
      if (!fixed) continue;
      const double dz = q.z() - *fixed;
      squares.push_back(dz * dz);
    }
    Value v;
    if (squares.empty()) return v;
    size_t kept = squares.size();
    if (trim_fraction > 0) {
      kept =
          std::max<size_t>(1, size_t(std::floor((1.0 - trim_fraction) * double(squares.size()))));
      std::nth_element(squares.begin(), squares.begin() + (kept - 1), squares.end());
    }
    double sum = 0;
    for (size_t i = 0; i < kept; ++i) sum += squares[i];
    v.mean_square = sum / double(kept);
    v.overlap_fraction = double(squares.size()) / double(points->size());
    // Fewer points on the surface must not look cheaper: penalise a shrinking overlap.
    const double shortfall = std::min(1.0, v.overlap_fraction / min_overlap_fraction);
    v.cost = v.mean_square / (shortfall * shortfall);
    return v;
  }
};

// One level: the design mesh drawn once (or `drawn` beforehand), the pose minimised from `pose`
// (which becomes the level's result). A coarse level (not the finest) stops earlier
// (coarse_xtol_factor).
DepthLevelReport RunLevel(render::DepthRenderer* renderer, const Mesh& mesh, int pixels,
                          const DrawnDepthLevel* drawn, const std::vector<Vec3>& points,
                          const DepthRegistrationOptions& options, bool coarse,
                          const OptimiserOptions& level_optimiser, Rigid3d& pose) {
  DepthLevelReport report;
  report.triangles = mesh.NumTriangles();
  report.pixels = pixels;
  DrawnDepthLevel own;
  if (!drawn && renderer) {
    const Timer render_timer;
    own.view = DepthLevelView(mesh, pixels, options);
    own.image = renderer->Render(mesh, Rigid3d(), own.view);
    own.seconds = render_timer.Seconds();
  } else if (!drawn) {
    own = DrawDepthLevel(mesh, pixels, options);
  }
  const DrawnDepthLevel& level = drawn ? *drawn : own;
  const render::View& view = level.view;
  const render::DepthImage& image = level.image;
  report.pixel_mm = 2 * view.half_width_mm / view.width_px;
  report.render_seconds = level.seconds;

  const LookupFunctional functional{
      &view, &image, &points, options.min_overlap_fraction, options.trim_fraction, {}};
  const Rigid3d reference = pose;
  const auto f = [&](const Vec6& p) {
    return functional.Evaluate(PoseFromParams(p, reference)).cost;
  };
  // A coarse level cannot be more accurate than its pixels and triangles: stop it earlier.
  OptimiserOptions this_level = level_optimiser;
  if (coarse) {
    this_level.xtol_rotation_urad *= options.coarse_xtol_factor;
    this_level.xtol_translation_um *= options.coarse_xtol_factor;
  }
  const OptimiserResult opt = Minimise(f, Vec6::Zero(), this_level);
  pose = PoseFromParams(opt.x, reference);
  const LookupFunctional::Value final_value = functional.Evaluate(pose);
  report.evaluations = opt.evaluations;
  report.cost_mm2 = final_value.cost;
  report.rms_um = std::sqrt(final_value.mean_square) * 1e3;
  report.overlap_fraction = final_value.overlap_fraction;
  report.termination = Str(ToString(level_optimiser.algorithm), ": ", opt.message);
  report.converged = IsConverged(opt.termination);
  report.optimise_seconds = opt.seconds;
  report.design_from_measurement = pose;
  return report;
}

}  // namespace

render::View DepthLevelView(const Mesh& mesh, int pixels, const DepthRegistrationOptions& options) {
  return render::OrthographicViewAlong(mesh.Bounds(), Vec3(0, 0, -1), pixels,
                                       options.view_margin_mm);
}

DrawnDepthLevel DrawDepthLevel(const Mesh& mesh, int pixels,
                               const DepthRegistrationOptions& options) {
  const Timer timer;
  DrawnDepthLevel d;
  d.view = DepthLevelView(mesh, pixels, options);
  d.image = render::RasteriseDepth(mesh, Rigid3d(), d.view);
  d.seconds = timer.Seconds();
  return d;
}

namespace {

// Every level that runs has a mesh, and an image drawn beforehand was drawn in its level's view
// and is as large; said before any level runs.
void CheckLevels(const std::vector<Mesh>& design_levels, const std::vector<bool>& run,
                 const std::vector<std::shared_ptr<const DrawnDepthLevel>>& drawn,
                 const DepthRegistrationOptions& options) {
  for (size_t k = 0; k < design_levels.size(); ++k) {
    if (!run[k]) continue;
    if (design_levels[k].NumTriangles() == 0)
      throw InvalidInputError(Str("RegisterByDepthBuffer: level ", k, "'s mesh is empty"));
    const DrawnDepthLevel* d = drawn.empty() ? nullptr : drawn[k].get();
    if (d && (!render::SameView(d->view, DepthLevelView(design_levels[k], options.pixels[k], options)) ||
              d->image.width != d->view.width_px || d->image.height != d->view.height_px))
      throw InvalidInputError(Str("RegisterByDepthBuffer: level ", k,
                                  "'s image drawn beforehand is not of its view (",
                                  d->image.width, " x ", d->image.height, " pixels)"));
  }
}

}  // namespace

void DepthRegistrationOptions::Validate() const {
  if (pixels.empty()) throw InvalidInputError("DepthRegistrationOptions.pixels: no levels");
  for (int p : pixels)
    if (p < 8 || p > 16384)
      throw InvalidInputError(
          Str("DepthRegistrationOptions.pixels: ", p, " (must be in [8, 16384])"));
  for (double c : chords_mm)
    if (!(c > 0) || !std::isfinite(c))
      throw InvalidInputError(
          Str("DepthRegistrationOptions.chords_mm: ", c, " (must be positive)"));
  optimiser.Validate();
  if (!(level_step_factor > 0 && level_step_factor <= 1))
    throw InvalidInputError(Str("DepthRegistrationOptions.level_step_factor: ", level_step_factor,
                                " (must be in (0, 1])"));
  if (!(coarse_xtol_factor >= 1) || !std::isfinite(coarse_xtol_factor))
    throw InvalidInputError(Str("DepthRegistrationOptions.coarse_xtol_factor: ", coarse_xtol_factor,
                                " (must be >= 1)"));
  if (!(min_overlap_fraction > 0 && min_overlap_fraction <= 1))
    throw InvalidInputError(Str("DepthRegistrationOptions.min_overlap_fraction: ",
                                min_overlap_fraction, " (must be in (0, 1])"));
  if (!(trim_fraction >= 0 && trim_fraction < 0.5))
    throw InvalidInputError(
        Str("DepthRegistrationOptions.trim_fraction: ", trim_fraction, " (must be in [0, 0.5))"));
  if (max_points < 0)
    throw InvalidInputError(
        Str("DepthRegistrationOptions.max_points: ", max_points, " (must be 0 or more)"));
  if (!(view_margin_mm > 0) || !std::isfinite(view_margin_mm))
    throw InvalidInputError(
        Str("DepthRegistrationOptions.view_margin_mm: ", view_margin_mm, " (must be positive)"));
}

std::vector<bool> DepthLevelsRun(const DepthRegistrationOptions& options, double initial_rms_um) {
  const size_t n = options.pixels.size();
  std::vector<bool> run(n, true);
  if (!options.skip_coarse_levels) return run;
  for (size_t k = 0; k + 1 < n && k < options.chords_mm.size(); ++k)
    run[k] = !(options.chords_mm[k] * 1e3 > initial_rms_um);
  return run;
}

DepthRegistrationResult RegisterByDepthBuffer(render::DepthRenderer* renderer,
                                              const std::vector<Mesh>& design_levels,
                                              const std::vector<Vec3>& points_in_measurement,
                                              const Rigid3d& design_from_measurement_initial,
                                              const DepthRegistrationOptions& options,
                                              double initial_rms_um,
    const std::vector<std::shared_ptr<const DrawnDepthLevel>>& drawn) {
  options.Validate();
  if (points_in_measurement.empty()) throw InvalidInputError("RegisterByDepthBuffer: no points");
  if (design_levels.size() != options.pixels.size())
    throw InvalidInputError(Str("RegisterByDepthBuffer: ", design_levels.size(),
                                " design levels but ", options.pixels.size(),
                                " viewport sizes (DepthRegistrationOptions.pixels)"));
  if (!drawn.empty() && drawn.size() != design_levels.size())
    throw InvalidInputError(Str("RegisterByDepthBuffer: ", drawn.size(),
                                " images drawn beforehand for ", design_levels.size(), " levels"));
  Timer total;
  DepthRegistrationResult result;
  Rigid3d pose = design_from_measurement_initial;
  size_t stride = 1;
  const std::vector<Vec3> thinned =
      ThinByStride(points_in_measurement, static_cast<size_t>(options.max_points), &stride);
  if (stride > 1)
    LogDebug("depth-buffer stage: one point in ", stride, " of ", points_in_measurement.size(),
             ", ", thinned.size(), " in all");
  const std::vector<Vec3>& points = thinned.empty() ? points_in_measurement : thinned;
  result.points_used = points.size();

  const std::vector<bool> run = DepthLevelsRun(options, initial_rms_um);
  CheckLevels(design_levels, run, drawn, options);

  OptimiserOptions level_optimiser = options.optimiser;
  for (size_t k = 0; k < design_levels.size(); ++k) {
    if (!run[k]) {
      const double chord_mm = options.chords_mm[k];
      DepthLevelReport report;
      report.triangles = design_levels[k].NumTriangles();
      report.pixels = options.pixels[k];
      report.skipped = true;
      report.converged = true;
      report.termination = Str("skipped: its chord ", chord_mm,
                               " mm is coarser than the starting pose's residual RMS ",
                               initial_rms_um, " um");
      report.design_from_measurement = pose;
      LogDebug("depth level ", k, ": ", report.termination);
      result.levels.push_back(report);
    } else {
      const DepthLevelReport& ran = result.levels.emplace_back(
          RunLevel(renderer, design_levels[k], options.pixels[k],
                   drawn.empty() ? nullptr : drawn[k].get(), points, options,
                   k + 1 < design_levels.size(), level_optimiser, pose));
      result.evaluations += ran.evaluations;
      LogDebug("depth level ", k, ": ", ran.triangles, " triangles, ", ran.pixels, " px (",
               ran.pixel_mm, " mm), ", ran.evaluations, " evaluations, rms ", ran.rms_um,
               " um, overlap ", ran.overlap_fraction, ", render ", ran.render_seconds,
               " s, optimise ", ran.optimise_seconds, " s, ", ran.termination);
    }

    // The next level starts where this one ended, with steps and box shrunk accordingly.
    level_optimiser.initial_step_rotation_rad *= options.level_step_factor;
    level_optimiser.initial_step_translation_mm *= options.level_step_factor;
    if (level_optimiser.bound_rotation_rad > 0) {
      level_optimiser.bound_rotation_rad =
          std::max(level_optimiser.bound_rotation_rad * options.level_step_factor,
                   3 * level_optimiser.initial_step_rotation_rad);
      level_optimiser.bound_translation_mm =
          std::max(level_optimiser.bound_translation_mm * options.level_step_factor,
                   3 * level_optimiser.initial_step_translation_mm);
    }
  }
  result.design_from_measurement = pose;
  result.converged = result.levels.back().converged;
  result.termination = result.levels.back().termination;
  result.seconds = total.Seconds();
  return result;
}

DepthRegistrationResult RegisterByDepthBuffer(render::DepthRenderer* renderer,
                                              const ExactSurface& design,
                                              const std::vector<Vec3>& points_in_measurement,
                                              const Rigid3d& design_from_measurement_initial,
                                              const DepthRegistrationOptions& options,
                                              double initial_rms_um) {
  options.Validate();
  if (options.chords_mm.size() != options.pixels.size())
    throw InvalidInputError(Str("DepthRegistrationOptions: ", options.chords_mm.size(),
                                " chords but ", options.pixels.size(), " viewport sizes"));
  // Only the levels that run are tessellated (a skipped one's mesh stays empty).
  const std::vector<Tessellation> tessellations =
      TessellateLevels(design, options.chords_mm, DepthLevelsRun(options, initial_rms_um));
  std::vector<Mesh> meshes;
  for (const Tessellation& t : tessellations) meshes.push_back(t.mesh);
  DepthRegistrationResult result =
      RegisterByDepthBuffer(renderer, meshes, points_in_measurement,
                            design_from_measurement_initial, options, initial_rms_um);
  for (size_t k = 0; k < result.levels.size(); ++k) {
    result.levels[k].chord_mm = tessellations[k].requested_chord_mm;
    result.levels[k].achieved_chord_mm = tessellations[k].achieved_chord_mm;
    result.levels[k].render_seconds += tessellations[k].seconds;
  }
  return result;
}

}  // namespace lensqc::registration
