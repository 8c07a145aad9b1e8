#include "registration/lens_registration.h"

#include <cmath>
#include <limits>
#include <sstream>

#include "core/errors.h"
#include "core/log.h"
#include "core/tessellation.h"
#include "core/timer.h"
#include "registration/thinning.h"

namespace lensqc::registration {

void LensRegistrationOptions::Validate() const {
  if (!initial_design_from_measurement.translation.allFinite() ||
      !initial_design_from_measurement.rotation.coeffs().allFinite())
    throw InvalidInputError(
        "LensRegistrationOptions.initial_design_from_measurement is not finite");
  initial_guess.Validate();
  if (depth_buffer_stage) depth_buffer.Validate();
  exact.Validate();
  if (exact_max_points < 0)
    throw InvalidInputError(Str("LensRegistrationOptions.exact_max_points: ", exact_max_points,
                                " (must be 0 or more)"));
}

std::string RegistrationResult::BriefReport() const {
  std::ostringstream out;
  out << "registration " << (converged ? "converged" : "NOT converged") << " (" << termination
      << ") in " << seconds << " s: residual RMS " << residual_rms_um << " um, max "
      << residual_max_abs_um << " um, overlap " << 100 * overlap_fraction << " %\n";
  for (const RegistrationStage& s : stages) {
    out << "  " << s.name << ": " << s.evaluations << " evaluations";
    if (!s.evaluations_per_level.empty()) {
      out << " (per level";
      for (int e : s.evaluations_per_level) out << " " << e;
      out << ")";
    }
    out << ", cost " << s.cost << " " << s.cost_units << ", exact RMS " << s.residual_rms_um
        << " um, " << s.seconds << " s, " << s.termination << "\n";
  }
  for (const UndeterminedDirection& d : undetermined)
    out << "  undetermined (held at the initial guess): " << d.description << "\n";
  out << "  standard uncertainty of this registration (a check refits after it): rotation x y z " << standard_uncertainty[0] << " "
      << standard_uncertainty[1] << " " << standard_uncertainty[2] << " urad, translation x y z "
      << standard_uncertainty[3] << " " << standard_uncertainty[4] << " " << standard_uncertainty[5]
      << " um";
  return out.str();
}

DesignLevels TessellateDesignLevels(const ExactSurface& design,
                                    const DepthRegistrationOptions& options) {
  options.Validate();
  DesignLevels levels;
  for (Tessellation& t : TessellateLevels(design, options.chords_mm)) {
    levels.meshes.push_back(std::move(t.mesh));
    levels.chords_mm.push_back(t.requested_chord_mm);
    levels.achieved_chords_mm.push_back(t.achieved_chord_mm);
    levels.seconds.push_back(t.seconds);
  }
  return levels;
}

RegistrationResult RegisterLens(const ExactSurface& design,
                                const std::vector<Vec3>& points,
                                const LensRegistrationOptions& options,
                                render::DepthRenderer* renderer, const DesignLevels* levels) {
  return RegisterLens(design, points, options, renderer,
                      [levels](const std::vector<bool>&) { return levels; });
}

RegistrationResult RegisterLens(const ExactSurface& design,
                                const std::vector<Vec3>& points,
                                const LensRegistrationOptions& options,
                                render::DepthRenderer* renderer,
                                const DesignLevelsSource& levels_when_needed) {
  options.Validate();
  if (points.empty()) throw InvalidInputError("RegisterLens: no points");
  Timer total;
  RegistrationResult result;
  Rigid3d pose = options.initial_design_from_measurement;
  // The residual RMS of the pose the depth-buffer stage starts from, where known (the guess's
  // refined subsample), against which it skips levels too coarse to improve it.
  double start_rms_um = std::numeric_limits<double>::infinity();

  if (options.automatic_initial_guess) {
    const InitialGuessResult guess = GuessLensPose(design, points, options.initial_guess);
    RegistrationStage s;
    s.name = "initial guess";
    s.converged = std::isfinite(guess.best_cost_um);
    s.termination = guess.message;
    s.evaluations = guess.candidates_tried;
    s.cost = guess.best_cost_um;
    s.cost_units = "um RMS (subsample)";
    s.residual_rms_um = guess.best_cost_um;
    s.seconds = guess.seconds;
    s.design_from_measurement = guess.design_from_measurement;
    result.rotationally_symmetric = guess.rotationally_symmetric;
    pose = guess.design_from_measurement;
    if (guess.candidates_refined > 0 && std::isfinite(guess.best_cost_um))
      start_rms_um = guess.best_cost_um;
    result.stages.push_back(s);
  }

  // The exact stage (and the stages' exact RMS) on every k-th point of a large set.
  size_t stride = 1;
  const std::vector<Vec3> thinned =
      ThinByStride(points, static_cast<size_t>(options.exact_max_points), &stride);
  const std::vector<Vec3>& exact_points = thinned.empty() ? points : thinned;
  if (stride > 1)
    LogDebug("exact refinement: one point in ", stride, " of ", points.size(), ", ",
             exact_points.size(), " in all");

  // The exact RMS of a stage's pose, so that each stage can be judged on the same scale.
  const auto exact_rms_um = [&](const Rigid3d& t) {
    std::vector<Vec3> q(exact_points.size());
    for (size_t i = 0; i < exact_points.size(); ++i) q[i] = t * exact_points[i];
    const std::vector<FootPoint> feet =
        ProjectSeeded(design, q, std::vector<Vec2>(q.size()), std::vector<char>(q.size(), 0),
                      options.exact.threads);
    double sq = 0;
    int n = 0;
    for (const FootPoint& f : feet)
      if (f.converged && f.inside) {
        sq += f.signed_distance_mm * f.signed_distance_mm;
        ++n;
      }
    return n > 0 ? std::sqrt(sq / n) * 1e3 : std::numeric_limits<double>::infinity();
  };

  // The exact stage's first pass measures the depth-buffer stage's pose on the same points, so
  // its initial RMS is that stage's exact RMS, unless its start differs (held components) or it
  // counts points outside the face.
  const bool exact_start_is_depth_rms =
      !options.exact.hold.Any() && options.exact.exclude_outside_face;
  if (options.depth_buffer_stage) {
    DepthRegistrationResult depth;
    const DesignLevels* levels =
        levels_when_needed ? levels_when_needed(DepthLevelsRun(options.depth_buffer, start_rms_um))
                           : nullptr;
    if (levels != nullptr) {
      if (levels->chords_mm != options.depth_buffer.chords_mm)
        throw InvalidInputError(
            "RegisterLens: the precomputed design levels were tessellated at other chords than "
            "options.depth_buffer.chords_mm");
      depth = RegisterByDepthBuffer(
          renderer, levels->meshes, points, pose, options.depth_buffer, start_rms_um,
          renderer ? std::vector<std::shared_ptr<const DrawnDepthLevel>>{} : levels->images);
      // Report the levels as the tessellating overload does; the tessellation time was spent once
      // for all registrations and is not charged to this one.
      for (size_t k = 0; k < depth.levels.size(); ++k) {
        depth.levels[k].chord_mm = levels->chords_mm[k];
        depth.levels[k].achieved_chord_mm = levels->achieved_chords_mm[k];
      }
    } else {
      depth = RegisterByDepthBuffer(renderer, design, points, pose, options.depth_buffer,
                                    start_rms_um);
    }
    RegistrationStage d;
    d.name = "depth buffer";
    d.converged = depth.converged;
    d.termination = depth.termination;
    d.evaluations = depth.evaluations;
    for (const DepthLevelReport& level : depth.levels)
      d.evaluations_per_level.push_back(level.evaluations);
    d.cost = depth.levels.back().cost_mm2;
    d.cost_units = "mm^2 (mean squared depth difference, finest level)";
    if (!exact_start_is_depth_rms) d.residual_rms_um = exact_rms_um(depth.design_from_measurement);
    d.seconds = depth.seconds;
    d.design_from_measurement = depth.design_from_measurement;
    pose = depth.design_from_measurement;
    result.stages.push_back(d);
  }

  const ExactRefinementResult exact = RefineExact(design, exact_points, pose, options.exact);
  if (options.depth_buffer_stage && exact_start_is_depth_rms)
    result.stages.back().residual_rms_um = exact.initial_rms_um;
  RegistrationStage s;
  s.name = "exact refinement";
  s.converged = exact.converged;
  s.termination = exact.message;
  s.evaluations = exact.iterations;
  s.cost = exact.cost;
  s.cost_units = "mm^2 (weighted mean square)";
  s.residual_rms_um = exact.residual_rms_um;
  s.seconds = exact.seconds;
  s.design_from_measurement = exact.design_from_measurement;
  result.stages.push_back(s);

  result.design_from_measurement = exact.design_from_measurement;
  result.converged = exact.converged;
  result.termination = exact.message;
  result.final_cost = exact.cost;
  result.overlap_fraction = double(exact.points_used) / double(exact_points.size());
  result.residual_rms_um = exact.residual_rms_um;
  result.residual_max_abs_um = exact.residual_max_abs_um;
  result.undetermined = exact.undetermined;
  result.standard_uncertainty = exact.standard_uncertainty;
  result.seconds = total.Seconds();
  // One line at the default level (a check's error must stand out as its last stderr line); the
  // stages' figures with --verbose.
  const std::string report = result.BriefReport();
  const size_t eol = report.find('\n');
  LogInfo(report.substr(0, eol));
  if (eol != std::string::npos) LogDebug(report.substr(eol + 1));
  return result;
}

}  // namespace lensqc::registration
