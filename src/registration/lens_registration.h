// The whole registration of a measured lens to its design:
//   initial guess (initial_guess.h) -> depth-buffer stage (depth_registration.h, optional)
//   -> exact refinement (exact_refinement.h).
// Every stage is reported separately (its own pose, cost, evaluations, seconds), so that for
// instance the depth-buffer result alone can be judged against the exact one.
#pragma once

#include <string>
#include <functional>
#include <memory>
#include <vector>

#include "core/exact_surface.h"
#include "core/mesh.h"
#include "core/rigid3.h"
#include "registration/depth_registration.h"
#include "registration/exact_refinement.h"
#include "registration/initial_guess.h"

namespace lensqc::registration {

struct LensRegistrationOptions {
  bool automatic_initial_guess = true;      // false: start from initial_design_from_measurement
  Rigid3d initial_design_from_measurement;  // start pose when automatic_initial_guess is false
  InitialGuessOptions initial_guess;        // the automatic guess
  bool depth_buffer_stage = true;           // run the depth-buffer stage (see RegisterLens)
  DepthRegistrationOptions depth_buffer;    // the depth-buffer stage
  ExactRefinementOptions exact;             // the final stage
  // More points than this are thinned to every k-th for the exact refinement and the stages'
  // exact RMS figures (0 keeps all): a pose from 10 000 points (u a few urad, 0.1 um) is as good
  // as a check needs to start its deviation rounds, which refit every point in the same 2 steps
  // (a million points: the same RMS and PV to 1e-10 um as from 200 000, 1.2 s sooner with the
  // probe compensation and the probe-radius diagnostic, which take the same subsample; 40 253
  // points: the exact stage 0.08 -> 0.02 s).
  int exact_max_points = 10000;

  // Throws InvalidInputError naming the field (nested options included).
  void Validate() const;
};

// One stage as it ran.
struct RegistrationStage {
  std::string name;         // "initial guess", "depth buffer", "exact refinement"
  bool converged = false;   // the stage's own stopping test was met
  std::string termination;  // why it stopped, in words
  int evaluations = 0;      // functional evaluations (candidates, GN iterations) in total
  std::vector<int> evaluations_per_level;  // per level of detail where the stage has levels
  double cost = 0.0;                // the stage's own final cost (its units are in `cost_units`)
  std::string cost_units;           // e.g. "um RMS", "mm^2"
  double residual_rms_um = 0.0;     // RMS exact signed distance at this stage's pose, um
  double seconds = 0.0;             // wall clock of the stage
  Rigid3d design_from_measurement;  // the pose this stage produced
};

struct RegistrationResult {
  Rigid3d design_from_measurement;        // final pose: x_in_design = this * x_in_measurement
  bool converged = false;                 // the final (exact) stage converged
  std::string termination;                // the final stage's termination in words
  std::vector<RegistrationStage> stages;  // in the order run
  double final_cost = 0.0;                // exact stage: sum w r^2 / sum w, mm^2
  double overlap_fraction = 0.0;          // points used by the exact stage / points given
  double residual_rms_um = 0.0;           // RMS signed distance of the used points, um
  double residual_max_abs_um = 0.0;       // largest |signed distance| of the used points, um
  std::vector<UndeterminedDirection> undetermined;  // directions held at their initial values
  Vec6 standard_uncertainty = Vec6::Zero();  // rotations urad (design x, y, z about its origin),
                                             // translations um; +inf where undetermined
  bool rotationally_symmetric = false;       // the initial guess found the design symmetric about z
  double seconds = 0.0;                      // all stages

  // A few lines for logs and reports: stages, evaluations, costs, undetermined directions.
  std::string BriefReport() const;
};

// The design's depth-buffer levels tessellated once, so that many registrations against one design
// (a batch of lenses) do not each tessellate it again (a fine PAL level takes a large share of a
// check's time).
struct DesignLevels {
  std::vector<Mesh> meshes;                // coarse to fine, one per depth-buffer level
  std::vector<double> chords_mm;           // requested chord of each level
  std::vector<double> achieved_chords_mm;  // measured chord of each level
  std::vector<double> seconds;             // tessellation time of each level
  // Each level's image drawn beforehand by DrawDepthLevel (null, or no entries: not drawn), used
  // where the CPU rasteriser would draw it.
  std::vector<std::shared_ptr<const DrawnDepthLevel>> images;
};

// Tessellates `design` at options.chords_mm. Throws InvalidInputError for invalid options.
DesignLevels TessellateDesignLevels(const ExactSurface& design,
                                    const DepthRegistrationOptions& options);

// Registers measured points (measurement frame) to an exact design. The depth-buffer stage runs
// when depth_buffer_stage is set, its images drawn by `renderer` where one is given (its EGL
// context current on this thread), else by the CPU rasteriser (render/software_depth.h); without
// the stage the exact refinement starts from the initial guess. `levels`, if given, are the
// design's depth-buffer levels made by TessellateDesignLevels with the same chords (checked) and
// are used instead of tessellating here. Throws InvalidInputError for invalid options or points or
// levels of other chords, RenderError from the renderer; expected outcomes (not converged, little
// overlap) are in the result.
RegistrationResult RegisterLens(const ExactSurface& design,
                                const std::vector<Vec3>& points,
                                const LensRegistrationOptions& options,
                                render::DepthRenderer* renderer = nullptr,
                                const DesignLevels* levels = nullptr);

// The same with the levels asked for only when the depth-buffer stage starts (after the initial
// guess), and only those it runs: `levels(run)` gets DepthLevelsRun's answer (true for each level
// the stage runs) and may wait for those (a check makes them on another thread meanwhile); the
// other levels' meshes may be empty. It returns null where this function is to tessellate them
// itself.
using DesignLevelsSource = std::function<const DesignLevels*(const std::vector<bool>& run)>;
RegistrationResult RegisterLens(const ExactSurface& design,
                                const std::vector<Vec3>& points,
                                const LensRegistrationOptions& options,
                                render::DepthRenderer* renderer,
                                const DesignLevelsSource& levels);

}  // namespace lensqc::registration
