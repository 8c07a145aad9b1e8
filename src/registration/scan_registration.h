// Registration of two range scans (or any two triangle meshes that overlap only partly) by the
// depth buffer: the paper's first application (Labsik, Sturm, Greiner, section 4.1), with the
// views it chose by hand chosen automatically and the rough alignment it made by hand optional.
//
// Functional. In each view the fixed surface is rendered ONCE for the whole registration, and
// samples of the moving surface (its triangles' centroids) are looked up in that depth image at
// every evaluation (as the lens path does: no render per evaluation). Only samples the view sees
// count: the moving surface is rendered once in every view at the initial pose, and a sample off
// that depth image by more than hidden_depth_spacings is hidden there (another part of the moving
// surface lies in front); at each level, samples whose surface turns more than max_tilt_deg away
// from the view are left out too. A looked-up sample whose depth difference exceeds the level's
// trim depth tau is an outlier (the other scan saw a different part of the object there) and
// costs tau^2 instead of dz^2: a truncated quadratic, so that a pose gains nothing by pushing
// samples into the trimmed set. Summed over the views and divided by the number of samples that
// land on the fixed surface (the overlap), and multiplied by (min_overlap_ratio * N0 / N)^2 when
// the overlap N falls below min_overlap_ratio times its value N0 at the level's start, so that
// no pose wins by sliding the scans apart. Centroids, not vertices: a mesh's creases run through
// its vertices, where interpolating a depth image between pixel centres errs to one side.
//
// Views. Range scans overlap partly, so views frame the OVERLAP (vertices of each surface within
// overlap_distance of the other): orthographic views along the principal directions of the
// overlap's normals (the eigenvectors of sum n n^T, each taken from the side its normals face),
// ranked by the overlap area they see (sum of max(0, n . d)), the weak ones dropped. A view along
// the dominant normal pins the depth direction; oblique ones pin the lateral shifts through the
// surface's slopes. Views are chosen once, at the initial pose, and may instead be given
// explicitly.
//
// Levels, coarse to fine, each with its own trim depth and number of samples (a stride through
// the visible centroids), each starting from the previous result with smaller steps. Every level
// but the finest is searched by BOBYQA on the functional above; the finest is refined by
// Gauss-Newton on the samples' point-to-plane distances to the fixed depth images (searched by
// BOBYQA first when it is the only level). A Gauss-Newton pose that loses the overlap (below
// min_overlap_ratio of the level's start) is not taken (the level then has not converged). The
// rendering costs the same at every level, so the levels refine by samples and trim, not by
// pixels, and need no decimated meshes.
//
// Units. Everything is in the input's length unit (metres for the Stanford scans): lengths in the
// options are multiples of the fixed mesh's sampling step ("spacings": its median edge length), so
// the defaults hold for any unit. Rotations are applied about the overlap's centroid.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/rigid3.h"
#include "registration/optimiser.h"

namespace lensqc::render {
class DepthRenderer;
}

namespace lensqc::registration {

// One view over the surfaces, in the FIXED surface's frame.
struct ScanViewSpec {
  Vec3 direction = -Vec3::UnitZ();  // the camera looks along this (need not be unit)
  Vec3 center = Vec3::Zero();       // the point the image is centred on, input unit
  double half_width = 0.0;          // half the image side, input unit; 0: fit the overlap
};

// One level of the registration.
struct ScanLevel {
  double trim_spacings = 2.0;  // trim depth tau, spacings
  int max_samples = 40000;     // moving samples looked up per evaluation (all views) at most
};

struct ScanRegistrationOptions {
  int pixels = 512;  // the depth images' longer side (rendered once per view)
  std::vector<ScanLevel> levels = {{8.0, 10000}, {2.0, 40000}};  // coarse to fine
  double hidden_depth_spacings = 1.0;  // a sample this far off its own depth image is hidden
  std::vector<ScanViewSpec> views;  // explicit views (fixed frame); empty: automatic
  int max_views = 4;                // automatic views at most
  double min_view_weight = 0.2;     // keep a view seeing at least this share of the best's area
  double overlap_distance_spacings = 4.0;  // overlap: vertices this close to the other surface
  double view_margin_spacings = 6.0;       // margin of each view around the overlap, spacings
  double min_overlap_ratio = 0.7;  // overlap below this share of the level's start is penalised
  double step_rotation_deg = 1.0;  // level 0's initial rotation step, deg
  double step_translation_spacings = 2.0;    // level 0's initial translation step, spacings
  double bound_rotation_deg = 10.0;          // level 0's search box half-width in rotation, deg
  double bound_translation_spacings = 30.0;  // ... and in translation, spacings
  double level_step_factor = 0.3;            // steps and box of level k+1 = level k's times this
  double xtol_rotation_urad = 20.0;          // finest level stops below this rotation step, urad
  double xtol_translation_spacings = 0.01;   // ... and this translation step, spacings
  double coarse_xtol_factor = 10.0;          // every level but the finest stops at xtol times this
  int max_evaluations_per_level = 600;       // cap on functional evaluations per level
  int gauss_newton_iterations = 30;          // the finest level's Gauss-Newton iterations at most
  double max_tilt_deg = 75.0;  // surface turned more than this from a view is left out of it
  double spacing = 0.0;  // the length unit of the fields above; 0: median edge of the fixed mesh

  // Throws InvalidInputError naming the field.
  void Validate() const;
};

// One level as it ran.
struct ScanLevelReport {
  double trim_depth = 0.0;          // tau, input unit
  long samples = 0;                 // moving samples looked up (all views: visible, strided)
  int evaluations = 0;              // functional evaluations
  double cost = 0.0;                // final penalised mean truncated square, input unit^2
  double residual_rms = 0.0;        // RMS depth difference of the untrimmed overlap samples
  long overlap_samples = 0;         // samples that land on the fixed surface, final pose
  double trimmed_fraction = 0.0;    // share of them beyond tau
  std::string termination;          // the optimiser's termination in words
  bool converged = false;           // the optimiser converged
  double seconds = 0.0;             // the whole level
  Rigid3d fixed_from_moving;        // pose at the end of the level
};

struct ScanRegistrationResult {
  Rigid3d fixed_from_moving;  // x_in_fixed = fixed_from_moving * x_in_moving
  bool converged = false;     // the finest level's optimiser converged
  std::string termination;    // the finest level's termination
  int evaluations = 0;        // over all levels
  double seconds = 0.0;       // all levels
  double spacing = 0.0;       // the spacing used (input unit)
  std::vector<ScanViewSpec> views;  // the views (fixed frame), chosen at the initial pose
  double pixel_size = 0.0;          // input unit per pixel (largest view)
  // Share of the moving mesh's vertices within overlap_distance of the fixed mesh's
  // vertices at the final pose: how much of the moving scan the fixed one also saw.
  double overlap_fraction = 0.0;
  double residual_rms = 0.0;      // finest level: RMS depth difference, untrimmed overlap samples
  double trimmed_fraction = 0.0;  // finest level: share of overlap samples beyond tau
  std::vector<ScanLevelReport> levels;  // coarse to fine
};

// Registers `moving` to `fixed`. The renderer's EGL context must be current. Throws
// InvalidInputError for invalid options, meshes without triangles, or no overlap at the initial
// pose (nothing to register); RenderError from the renderer.
ScanRegistrationResult RegisterScans(render::DepthRenderer& renderer,
                                     const Mesh& fixed,
                                     const Mesh& moving,
                                     const Rigid3d& fixed_from_moving_initial,
                                     const ScanRegistrationOptions& options = {});

// Share of `moving` vertices (transformed by fixed_from_moving) with a `fixed` vertex within
// `distance` (input unit), from a voxel hash; 0 for an empty mesh.
double OverlapFraction(const Mesh& fixed,
                       const Mesh& moving,
                       const Rigid3d& fixed_from_moving,
                       double distance);

// Median edge length of a mesh (its sampling step); 0 without triangles.
double MedianEdgeLength(const Mesh& mesh);

struct ScanInitialGuessOptions {
  // Rotations tried about each principal axis of the fixed scan, on top of each principal-axes
  // alignment (and of no rotation), deg. Partial scans' principal axes differ by roughly the angle
  // between the scanner's views, so the alignment alone is not enough.
  std::vector<double> extra_angles_deg = {-90, -75, -60, -45, -30, -15, 15, 30, 45, 60, 75, 90};
  int score_points = 600;          // moving vertices scored per candidate (a strided subsample)
  double score_radius_rel = 0.02;  // inlier radius of the score, times the fixed bounds diagonal
  int translation_iterations = 8;  // centroid-of-matches shifts per candidate before scoring
  int climb_candidates = 12;       // best candidates hill-climbed in rotation before refinement
  std::vector<double> climb_steps_deg = {8.0, 4.0, 2.0};  // hill-climbing turns, coarse first
  int refine_candidates = 4;         // best distinct candidates refined by the coarse level
  double min_separation_deg = 20.0;  // refined candidates differ at least this much

  // Throws InvalidInputError naming the field.
  void Validate() const;
};

struct ScanInitialGuessResult {
  Rigid3d fixed_from_moving;   // the best candidate after its coarse depth registration
  int candidates_scored = 0;   // rotations scored
  int candidates_refined = 0;  // of those, refined by the depth engine's coarse levels
  double best_score = 0.0;     // the winner's score (share of matched points) after refinement
  int evaluations = 0;         // depth functional evaluations spent
  double seconds = 0.0;
};

// Automatic rough alignment of two scans without a prior pose:
// 1. Candidates: the principal axes of both (centroid and covariance eigenvectors; the four sign
//    choices that give a proper rotation) and no rotation at all, each combined with extra turns
//    about the fixed scan's principal axes (every 15 deg up to 90).
// 2. Each candidate is shifted onto its matches and scored by the share of moving points near a
//    fixed point whose normal agrees within 60 deg (scans face their scanners, so this rules out
//    poses that lay one scan upside down onto the other).
// 3. The best ones are hill-climbed in rotation (shrinking turns about the fixed axes through the
//    moving centroid), then the best few distinct ones are refined by RegisterScans on all levels
//    but the finest (with a doubled search box); the best score after refinement wins.
// Throws as RegisterScans does.
ScanInitialGuessResult GuessScanPose(render::DepthRenderer& renderer,
                                     const Mesh& fixed,
                                     const Mesh& moving,
                                     const ScanRegistrationOptions& registration = {},
                                     const ScanInitialGuessOptions& options = {});

}  // namespace lensqc::registration
