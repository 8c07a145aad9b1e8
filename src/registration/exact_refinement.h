// Exact refinement: Gauss-Newton on the signed distances of measured points to the exact design
// surface (ExactSurface::Project), for sub-micrometre lens work. The last stage of every
// registration; the depth-buffer stage only has to bring the pose into its (wide) basin.
//
// Each iteration projects every transformed point T p_i onto the design (seeded with the previous
// iteration's foot point uv), forms r_i = n_i . (T p_i - f_i) and the point-to-plane Jacobian
// J_i = [ (T p_i x n_i)^T, n_i^T ] of an increment (omega, t) applied in the design frame
// (T <- exp(omega) T + t, i.e. rotation about the design's origin/apex). Robust weights (Huber or
// Tukey) use a scale from the median absolute deviation of the residuals.
//
// Ill-conditioning: the normal matrix H = J^T W J is formed with rotations scaled by a
// characteristic length L (mm per rad), so that all six columns are lengths. Eigenvalues below
// undetermined_relative_eigenvalue * lambda_max mark directions the data cannot determine (three
// rotations about the centre of a sphere; rotation about a torus's own axis; rotation about the
// axis of a surface of revolution). Rule: every update is the minimum-norm solution in the
// well-determined subspace (the pseudo-inverse of H), so undetermined directions keep the initial
// guess's values.
//
// Held degrees of freedom (a constrained best fit, `--hold`): with a reference pose R (the
// fixture's design_from_machine) the rigid motion E = R * design_from_measurement^-1 carries the
// design onto the made surface in the design frame (made = E * design). E's components are its
// rotation vector (angle * axis: rotations about the design's x, y, z through its origin) and its
// translation (along design x, y, z). A held component stays at the reference's value, zero,
// throughout the fit: the fit then moves in the remaining components of E only. Holding rz alone
// means E has no twist about the optical axis (the z component of a rotation vector is zero
// exactly when the swing-twist twist about z is).
#pragma once

#include <array>
#include <limits>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/rigid3.h"
#include "registration/pose_params.h"

namespace lensqc::registration {

enum class RobustKernel {
  kNone,   // plain least squares
  kHuber,  // quadratic within huber_k_sigmas, linear beyond
  kTukey,  // biweight: zero weight beyond tukey_c_sigmas
};

const char* ToString(RobustKernel kernel);
// Parses "none", "huber", "tukey"; throws InvalidInputError naming `what`.
RobustKernel ParseRobustKernel(const std::string& text, const std::string& what);

// The six components of E (see above), in the order of the covariance: rx, ry, rz, tx, ty, tz.
struct HeldDofs {
  std::array<bool, 6> held{};  // true: that component of E stays at the reference's value
  bool Any() const;
  int Count() const;
  std::string ToString() const;  // "rx,tz"; "" when none is held
};
// Parses "rx,ry,rz,tx,ty,tz" (any non-empty subset, any order, no repeats); throws
// InvalidInputError naming `what` with the offending word.
HeldDofs ParseHeldDofs(const std::string& text, const std::string& what);

struct ExactRefinementOptions {
  int max_iterations = 50;                 // Gauss-Newton steps that project every point, at most
  // Steps on the last foot points' tangent planes after each full step (no projection; each
  // costs a tenth of one), at most; 0: every step projects every point.
  int plane_steps = 20;
  double translation_tolerance_um = 1e-3;  // converged when a step moves less than this, um
  double rotation_tolerance_urad = 1e-2;   // ... and turns less than this, urad
  RobustKernel robust_kernel = RobustKernel::kHuber;  // weighting of large residuals
  double huber_k_sigmas = 1.345;      // Huber threshold in robust scales (95 % efficiency)
  double tukey_c_sigmas = 4.685;      // Tukey cut-off in robust scales (95 % efficiency)
  double min_robust_scale_um = 0.05;  // floor of the MAD scale (noise-free data), um
  bool exclude_outside_face = true;   // drop points whose foot point is outside the trim
  double undetermined_relative_eigenvalue = 1e-8;  // threshold on lambda / lambda_max (scaled H)
  double characteristic_length_mm = 0.0;  // L; 0 = RMS distance of the points from the origin
  double max_step_rotation_rad = 0.05;    // a longer Gauss-Newton step is shortened to this
  double max_step_translation_mm = 2.0;   // ... and to this translation, mm
  int threads = 0;                        // foot-point threads; 0 = hardware concurrency
  HeldDofs hold;                          // components of E kept at the reference's (none)
  Rigid3d hold_reference;  // R: the design_from_measurement at which E is the identity (fixture)

  // Throws InvalidInputError naming the field.
  void Validate() const;
};

// A direction of pose space the data do not determine, as a rigid motion.
struct UndeterminedDirection {
  Vec6 direction_scaled =
      Vec6::Zero();         // unit (L * omega, t), rotation first (scaled normal matrix)
  bool is_rotation = true;  // false: a pure translation
  Vec3 axis_direction = Vec3::UnitZ();  // unit rotation axis, or the translation direction
  Vec3 axis_point_mm = Vec3::Zero();    // point of the axis closest to the design origin
  double pitch_mm_per_rad = 0.0;        // translation along the axis per radian (screw motion)
  double relative_eigenvalue = 0.0;     // lambda / lambda_max
  std::string description;              // "rotation about an axis through (x, y, z) mm ..."
};

struct ExactRefinementResult {
  Rigid3d design_from_measurement;   // refined pose
  int iterations = 0;                // Gauss-Newton steps taken, each after projecting every point
  int plane_steps = 0;               // steps taken on tangent planes between them (plane_steps)
  bool converged = false;            // the last step was below both tolerances
  std::string message;               // why it stopped
  // RMS signed distance at the starting pose (as the chart starts it: held components moved to
  // the reference's) of the points whose foot point converged (inside the face where
  // exclude_outside_face), unweighted: the start's quality on the scale every stage reports;
  // +inf where no point has one.
  double initial_rms_um = std::numeric_limits<double>::infinity();
  // The figures below are those of the last linearisation: at the final pose, or, when the last
  // step moved less than the tolerances, at the pose before it (no further pass over the points).
  double residual_rms_um = 0.0;      // RMS signed distance of the used points
  double residual_max_abs_um = 0.0;  // largest |signed distance| of the used points
  double robust_scale_um = 0.0;      // MAD scale of the final residuals
  double cost = 0.0;                 // sum of w_i r_i^2 / sum w_i, mm^2
  int points_total = 0;              // points given
  int points_used = 0;           // points with a converged foot point inside the face, weight > 0
  int points_outside = 0;        // foot point outside the trimmed face (excluded if so set)
  int points_not_converged = 0;  // foot-point iteration failed (excluded)
  int points_zero_weight = 0;    // rejected by the Tukey kernel
  double characteristic_length_mm = 0.0;  // L used to scale rotations
  HeldDofs held;  // the components of E that were held (options.hold)
  // Eigenvalues of the scaled normal matrix, ascending (dimensionless: J is scaled to lengths);
  // of all six DOFs, held or not: what the data determine.
  Vec6 eigenvalues = Vec6::Zero();
  Mat6 eigenvectors = Mat6::Zero();  // columns, unit, scaled coordinates (L * omega, t)
  // Eigen-directions below the threshold among the DOFs that were free (not held).
  std::vector<UndeterminedDirection> undetermined;
  // sigma^2 (J^T W J)^+ in physical units: rotations (rad, about the design origin) then
  // translations (mm), of the left increment (exp(omega), t) of design_from_measurement. Zero
  // along undetermined directions (they are held, not estimated) and along held components of E.
  Mat6 covariance = Mat6::Zero();
  // Per-DOF standard uncertainty: rotations about the design's x, y, z axes through its origin in
  // urad, translations in um. +infinity for a DOF that an undetermined direction involves.
  Vec6 standard_uncertainty = Vec6::Zero();
  double seconds = 0.0;
};

// Refines design_from_measurement. Throws InvalidInputError for invalid options, no points or
// non-finite input. Too few usable points (< 6) is an outcome: converged = false, with a message.
// `seeds_uv`, when given (one per point; a non-finite one is none), start the first iteration's
// foot-point searches: a refit from a nearby pose (the deviation rounds) needs no fresh search.
ExactRefinementResult RefineExact(const ExactSurface& design,
                                  const std::vector<Vec3>& points_in_measurement,
                                  const Rigid3d& design_from_measurement_initial,
                                  const ExactRefinementOptions& options,
                                  const std::vector<Vec2>* seeds_uv = nullptr);

// Foot points of many queries with per-query seeds (`seeds[i]` used where `have_seed[i]`), spread
// over `threads` threads (0 = hardware concurrency). The design must be thread-safe (it is, by the
// ExactSurface contract). An exception of a projection on any thread is rethrown here.
std::vector<FootPoint> ProjectSeeded(const ExactSurface& design,
                                     const std::vector<Vec3>& queries,
                                     const std::vector<Vec2>& seeds,
                                     const std::vector<char>& have_seed,
                                     int threads);

}  // namespace lensqc::registration
