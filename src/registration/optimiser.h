// Derivative-free minimisation of a 6-parameter pose functional with NLopt (Powell's family).
// The functional is a black box (a depth-image distance has no usable derivatives), so the
// optimisers are PRAXIS (Brent's form of Powell's direction-set method, the paper's choice),
// BOBYQA (Powell's later trust-region method: on a PAL lens of 2 824 points started 0.5 mm / 1 deg
// and 2 mm / 3 deg off it needed 2-3x fewer evaluations than PRAXIS and never failed, where PRAXIS
// failed 2 runs of 3) and Nelder-Mead for comparison.
//
// Parameters are those of pose_params.h: three quaternion components (about half a rotation angle
// in rad) and three translations in mm. Steps and tolerances are given in physical units (rad,
// urad, mm, um) and converted here; internally every parameter is divided by its initial step so
// that the optimiser sees a problem of unit scale in all six directions.
#pragma once

#include <functional>
#include <string>

#include "registration/pose_params.h"

namespace lensqc::registration {

enum class OptimiserAlgorithm {
  kPraxis,      // NLopt LN_PRAXIS
  kBobyqa,      // NLopt LN_BOBYQA (needs the bounds box)
  kNelderMead,  // NLopt LN_NELDERMEAD
};

// "praxis", "bobyqa", "neldermead".
const char* ToString(OptimiserAlgorithm algorithm);
// Parses the names ToString gives; throws InvalidInputError naming `what` otherwise.
OptimiserAlgorithm ParseOptimiserAlgorithm(const std::string& text, const std::string& what);

struct OptimiserOptions {
  OptimiserAlgorithm algorithm = OptimiserAlgorithm::kBobyqa;  // which method
  double initial_step_rotation_rad = 0.01;   // first probing step of each rotation DOF, rad
  double initial_step_translation_mm = 0.2;  // first probing step of each translation DOF, mm
  double xtol_rotation_urad = 1.0;           // stop when rotation steps fall below this, urad
  double xtol_translation_um = 0.5;          // stop when translation steps fall below this, um
  double ftol_relative = 0.0;                // stop on this relative change of f; 0 = off
  int max_evaluations = 2000;                // hard cap on functional evaluations
  // Half-widths of the box around x0 the search is confined to (the expected misplacement). BOBYQA
  // needs them (> the initial step); for PRAXIS and Nelder-Mead 0 means unbounded.
  double bound_rotation_rad = 0.1;    // rad
  double bound_translation_mm = 2.0;  // mm

  // Throws InvalidInputError naming the field.
  void Validate() const;
};

enum class OptimiserTermination {
  kConvergedXtol,    // parameter steps fell below xtol
  kConvergedFtol,    // relative change of f fell below ftol
  kConvergedOther,   // the method's own stopping test (NLopt's generic success: BOBYQA/PRAXIS
                     // found no further decrease at the current step size)
  kRoundoffLimited,  // no further progress possible in floating point (best point returned)
  kMaxEvaluations,   // stopped at max_evaluations: not converged
  kFailure,          // NLopt failed (invalid arguments, out of memory, non-finite f, ...)
};

const char* ToString(OptimiserTermination termination);
// kConvergedXtol, kConvergedFtol, kConvergedOther and kRoundoffLimited count as converged.
bool IsConverged(OptimiserTermination termination);

struct OptimiserResult {
  Vec6 x = Vec6::Zero();      // the best parameters evaluated (physical units)
  double cost = 0.0;          // f(x)
  double initial_cost = 0.0;  // f(x0)
  int evaluations = 0;        // calls of f
  OptimiserTermination termination = OptimiserTermination::kFailure;
  std::string message;   // termination in words, with NLopt's own code name
  double seconds = 0.0;  // wall clock of the whole minimisation
};

// Minimises f from x0. f may return +inf or NaN for invalid poses (treated as +inf). The best point
// evaluated is returned even when NLopt stops with an error. Throws InvalidInputError for invalid
// options or a non-finite x0.
OptimiserResult Minimise(const std::function<double(const Vec6&)>& f,
                         const Vec6& x0,
                         const OptimiserOptions& options);

}  // namespace lensqc::registration
