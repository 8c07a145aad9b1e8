// The depth-buffer stage (Labsik, Sturm, Greiner), in a variant 30x faster per evaluation (0.045
// against 1.5 ms at 256 px on llvmpipe) and more accurate (0.20 against 3.0 um largest error on a
// PAL lens) than the paper's, which renders the triangulated measurement: the FIXED design is
// tessellated and rendered ONCE per level into a depth image (orthographic, looking down the
// optical axis over the design, near/far fixed from its bounds: DepthLevelView), and each
// evaluation transforms the MOVING measured points by
// the candidate pose and looks their depth up bilinearly in that image:
//   f(pose) = mean over points landing on the surface of (depth(T p) - image(T p))^2,
// multiplied by (min_overlap_fraction / overlap)^2 when the overlap shrinks below the minimum, with
// optionally the largest residuals trimmed. Minimised derivative-free (optimiser.h) from coarse to
// fine levels (tessellation chord and viewport), each level starting from the previous result.
// Rendering the triangulated measurement instead would bias the fit by its chord sag.
//
// What remains is the sag of the flat triangles and pixels (about 0.1 um at a 0.2 um chord and
// 0.13 mm pixels); the exact refinement removes it.
#pragma once

#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/mesh.h"
#include "core/rigid3.h"
#include "registration/optimiser.h"
#include "render/view.h"

namespace lensqc::render {
class DepthRenderer;
}

namespace lensqc::registration {

struct DepthRegistrationOptions {
  std::vector<double> chords_mm = {0.02, 0.002,
                                   0.0002};   // design tessellation per level, coarse first
  std::vector<int> pixels = {128, 256, 512};  // viewport (square) per level
  OptimiserOptions optimiser;  // level 0's optimiser; later levels scale steps and box down
  double level_step_factor =
      0.2;  // initial steps and box of level k+1 = those of level k times this
  double coarse_xtol_factor =
      10.0;  // xtol of every level but the finest = optimiser xtol times this
  double min_overlap_fraction =
      0.8;                      // below this share of points on the surface the cost is penalised
  double trim_fraction = 0.0;   // share of the largest squared residuals left out, in [0, 0.5)
  double view_margin_mm = 2.0;  // margin of the view around the design's bounds, mm
  // More measured points than this are thinned to every k-th (k the smallest stride that leaves
  // at most this many) for this stage; 0 keeps all. A 40 000-point or a million-point scan then
  // costs what 5 000 points do (the stage's micrometre start is the exact refinement's, which
  // fits its own subsample, and the check's deviation rounds every point: 40 253 points, the same
  // RMS and PV to 1e-10 um as from 20 000, the stage 0.05 -> 0.01 s).
  int max_points = 5000;
  // A level whose tessellation chord is coarser than the starting pose's residual RMS (when the
  // caller knows it: RegisterLens after its initial guess) is skipped, since its mesh is further
  // from the design than the points already are: a coarse level serves a start it can improve
  // on (a fixture's, a poor guess), and the finest level always runs. false: every level runs.
  bool skip_coarse_levels = true;

  // Throws InvalidInputError naming the field (the optimiser's fields included).
  void Validate() const;
};

// One level as it ran.
struct DepthLevelReport {
  double chord_mm = 0.0;            // requested tessellation chord
  double achieved_chord_mm = 0.0;   // measured chord of the tessellation (0 for given meshes)
  size_t triangles = 0;             // of the rendered design mesh (0: skipped before it was made)
  int pixels = 0;                   // viewport width = height
  double pixel_mm = 0.0;            // pixel size
  int evaluations = 0;              // functional evaluations of this level
  double cost_mm2 = 0.0;            // final mean squared depth difference (penalised), mm^2
  double rms_um = 0.0;              // sqrt of the unpenalised mean square, um
  double overlap_fraction = 0.0;    // points landing on the rendered surface at the final pose
  std::string termination;          // the optimiser's termination in words, or why it was skipped
  bool converged = false;           // the optimiser converged
  bool skipped = false;             // not run (skip_coarse_levels): its chord exceeds the start's RMS
  double render_seconds = 0.0;      // tessellation + the one render of the level (neither where
                                    // the mesh and image were made beforehand)
  double optimise_seconds = 0.0;    // the minimisation
  Rigid3d design_from_measurement;  // pose at the end of the level
};

struct DepthRegistrationResult {
  Rigid3d design_from_measurement;       // pose after the finest level
  bool converged = false;                // the finest level's optimiser converged
  std::string termination;               // the finest level's termination
  std::vector<DepthLevelReport> levels;  // coarse to fine
  int evaluations = 0;                   // over all levels
  size_t points_used = 0;                // measured points looked up in each evaluation
  double seconds = 0.0;                  // all levels
};

// Which levels RegisterByDepthBuffer runs from a start of residual RMS `initial_rms_um`
// (infinite: unknown): all but those skip_coarse_levels skips; the finest always.
std::vector<bool> DepthLevelsRun(const DepthRegistrationOptions& options, double initial_rms_um);

// The view level `mesh` is drawn in: orthographic along -z over the mesh's bounds widened by
// options.view_margin_mm, pixels x pixels. It depends on the design alone (a point the optimiser
// moves beyond the design's bounds would find no surface there in any view), so a level's image can
// be drawn before the registration starts, and once for every lens of a design.
render::View DepthLevelView(const Mesh& mesh, int pixels, const DepthRegistrationOptions& options);

// A level's image drawn beforehand, with the view it was drawn in and what drawing it cost.
struct DrawnDepthLevel {
  render::View view;
  render::DepthImage image;
  double seconds = 0.0;  // the drawing's wall time
};

// A level's image drawn by the CPU rasteriser in DepthLevelView (what RegisterByDepthBuffer draws
// without a renderer).
DrawnDepthLevel DrawDepthLevel(const Mesh& mesh, int pixels,
                               const DepthRegistrationOptions& options);

// Registers measured points to design meshes given coarse to fine (one level per mesh; the
// viewport of level k is options.pixels[k], its chord options.chords_mm[k] where given, used only
// to skip a level coarser than `initial_rms_um`, the residual RMS of the starting pose if known
// (infinite: unknown, no level skipped); a skipped level's mesh may be empty). Each level's image
// is `drawn[k]` where given (DrawDepthLevel's, drawn beforehand in the level's view: checked; the
// level's render_seconds are then the drawing's, the stage's seconds do not include them), else
// drawn by `renderer` (its EGL context current on this thread) or, where it is null, by the CPU
// rasteriser (render/software_depth.h: the same pixels and depths to float rounding, without a
// GPU context's start). Throws InvalidInputError for invalid options, no points, a levels/pixels
// count mismatch, a level run with an empty mesh, or an image drawn in another view than its
// level's; RenderError from the renderer.
DepthRegistrationResult RegisterByDepthBuffer(
    render::DepthRenderer* renderer, const std::vector<Mesh>& design_levels,
    const std::vector<Vec3>& points_in_measurement, const Rigid3d& design_from_measurement_initial,
    const DepthRegistrationOptions& options,
    double initial_rms_um = std::numeric_limits<double>::infinity(),
    const std::vector<std::shared_ptr<const DrawnDepthLevel>>& drawn = {});

// The same with the levels tessellated from the exact design at options.chords_mm.
DepthRegistrationResult RegisterByDepthBuffer(render::DepthRenderer* renderer,
                                              const ExactSurface& design,
                                              const std::vector<Vec3>& points_in_measurement,
                                              const Rigid3d& design_from_measurement_initial,
                                              const DepthRegistrationOptions& options,
                                              double initial_rms_um =
                                                  std::numeric_limits<double>::infinity());

}  // namespace lensqc::registration
