#include "registration/optimiser.h"

#include <cmath>
#include <limits>
#include <nlopt.hpp>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"

namespace lensqc::registration {
namespace {

nlopt::algorithm ToNlopt(OptimiserAlgorithm a) {
  switch (a) {
    case OptimiserAlgorithm::kPraxis:
      return nlopt::LN_PRAXIS;
    case OptimiserAlgorithm::kBobyqa:
      return nlopt::LN_BOBYQA;
    case OptimiserAlgorithm::kNelderMead:
      return nlopt::LN_NELDERMEAD;
  }
  return nlopt::LN_BOBYQA;
}

// Per-parameter scale: the initial step in parameter units. A quaternion component is about half
// the rotation angle, hence the factor 1/2.
Vec6 ParameterScale(const OptimiserOptions& o) {
  Vec6 s;
  s.head<3>().setConstant(0.5 * o.initial_step_rotation_rad);
  s.tail<3>().setConstant(o.initial_step_translation_mm);
  return s;
}

struct Objective {
  const std::function<double(const Vec6&)>* f;
  Vec6 x0;
  Vec6 scale;
  int evaluations = 0;
  double best_cost = std::numeric_limits<double>::infinity();
  Vec6 best_x = Vec6::Zero();
  double first_cost = std::numeric_limits<double>::infinity();
};

double Evaluate(unsigned n, const double* y, double* grad, void* data) {
  (void)n;
  (void)grad;  // derivative-free algorithms only
  auto* obj = static_cast<Objective*>(data);
  Vec6 x;
  for (int i = 0; i < 6; ++i) x[i] = obj->x0[i] + y[i] * obj->scale[i];
  double value = (*obj->f)(x);
  if (!std::isfinite(value)) value = std::numeric_limits<double>::max();
  if (obj->evaluations == 0) obj->first_cost = value;
  ++obj->evaluations;
  if (value < obj->best_cost) {
    obj->best_cost = value;
    obj->best_x = x;
  }
  return value;
}

}  // namespace

const char* ToString(OptimiserAlgorithm algorithm) {
  switch (algorithm) {
    case OptimiserAlgorithm::kPraxis:
      return "praxis";
    case OptimiserAlgorithm::kBobyqa:
      return "bobyqa";
    case OptimiserAlgorithm::kNelderMead:
      return "neldermead";
  }
  return "?";
}

OptimiserAlgorithm ParseOptimiserAlgorithm(const std::string& text, const std::string& what) {
  for (OptimiserAlgorithm a :
       {OptimiserAlgorithm::kPraxis, OptimiserAlgorithm::kBobyqa, OptimiserAlgorithm::kNelderMead})
    if (text == ToString(a)) return a;
  throw InvalidInputError(
      Str(what, ": unknown optimiser '", text, "' (expected praxis, bobyqa or neldermead)"));
}

const char* ToString(OptimiserTermination termination) {
  switch (termination) {
    case OptimiserTermination::kConvergedXtol:
      return "converged (xtol)";
    case OptimiserTermination::kConvergedFtol:
      return "converged (ftol)";
    case OptimiserTermination::kConvergedOther:
      return "converged (method's own test)";
    case OptimiserTermination::kRoundoffLimited:
      return "converged (roundoff limited)";
    case OptimiserTermination::kMaxEvaluations:
      return "stopped at max evaluations";
    case OptimiserTermination::kFailure:
      return "failed";
  }
  return "?";
}

bool IsConverged(OptimiserTermination t) {
  return t == OptimiserTermination::kConvergedXtol || t == OptimiserTermination::kConvergedFtol ||
         t == OptimiserTermination::kConvergedOther || t == OptimiserTermination::kRoundoffLimited;
}

void OptimiserOptions::Validate() const {
  auto positive = [](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v))
      throw InvalidInputError(Str("OptimiserOptions.", name, " must be positive (got ", v, ")"));
  };
  positive(initial_step_rotation_rad, "initial_step_rotation_rad");
  positive(initial_step_translation_mm, "initial_step_translation_mm");
  positive(xtol_rotation_urad, "xtol_rotation_urad");
  positive(xtol_translation_um, "xtol_translation_um");
  if (!(ftol_relative >= 0) || !std::isfinite(ftol_relative))
    throw InvalidInputError(
        Str("OptimiserOptions.ftol_relative must be >= 0 (got ", ftol_relative, ")"));
  if (max_evaluations < 1)
    throw InvalidInputError(
        Str("OptimiserOptions.max_evaluations must be >= 1 (got ", max_evaluations, ")"));
  if (!(bound_rotation_rad >= 0) || !std::isfinite(bound_rotation_rad))
    throw InvalidInputError(
        Str("OptimiserOptions.bound_rotation_rad must be >= 0 (got ", bound_rotation_rad, ")"));
  if (!(bound_translation_mm >= 0) || !std::isfinite(bound_translation_mm))
    throw InvalidInputError(
        Str("OptimiserOptions.bound_translation_mm must be >= 0 (got ", bound_translation_mm, ")"));
  if (algorithm == OptimiserAlgorithm::kBobyqa) {
    if (!(bound_rotation_rad > initial_step_rotation_rad))
      throw InvalidInputError(Str("OptimiserOptions.bound_rotation_rad (", bound_rotation_rad,
                                  ") must exceed initial_step_rotation_rad for bobyqa"));
    if (!(bound_translation_mm > initial_step_translation_mm))
      throw InvalidInputError(Str("OptimiserOptions.bound_translation_mm (", bound_translation_mm,
                                  ") must exceed initial_step_translation_mm for bobyqa"));
  }
  if ((bound_rotation_rad > 0) != (bound_translation_mm > 0))
    throw InvalidInputError(
        "OptimiserOptions.bound_rotation_rad and bound_translation_mm must be "
        "both positive or both 0");
}

OptimiserResult Minimise(const std::function<double(const Vec6&)>& f,
                         const Vec6& x0,
                         const OptimiserOptions& options) {
  options.Validate();
  if (!x0.allFinite()) throw InvalidInputError("Minimise: x0 is not finite");
  Timer timer;
  Objective obj{&f, x0, ParameterScale(options)};

  nlopt::opt opt(ToNlopt(options.algorithm), 6);
  opt.set_min_objective(&Evaluate, &obj);
  // In scaled units every initial step is 1.
  opt.set_initial_step(std::vector<double>(6, 1.0));
  // NLopt's BOBYQA derives its one final trust-region radius from the LARGEST scaled xtol (and
  // PRAXIS has one tolerance too), so the loosest unit would decide for all six: use the strictest
  // scaled tolerance everywhere, which meets both physical tolerances.
  double xtol_scaled = std::numeric_limits<double>::infinity();
  for (int i = 0; i < 3; ++i)
    xtol_scaled = std::min(xtol_scaled, 0.5 * options.xtol_rotation_urad * 1e-6 / obj.scale[i]);
  for (int i = 3; i < 6; ++i)
    xtol_scaled = std::min(xtol_scaled, options.xtol_translation_um * 1e-3 / obj.scale[i]);
  opt.set_xtol_abs(std::vector<double>(6, xtol_scaled));
  if (options.ftol_relative > 0) opt.set_ftol_rel(options.ftol_relative);
  opt.set_maxeval(options.max_evaluations);
  if (options.bound_rotation_rad > 0) {
    std::vector<double> upper(6);
    for (int i = 0; i < 3; ++i) upper[i] = 0.5 * options.bound_rotation_rad / obj.scale[i];
    for (int i = 3; i < 6; ++i) upper[i] = options.bound_translation_mm / obj.scale[i];
    std::vector<double> lower(6);
    for (int i = 0; i < 6; ++i) lower[i] = -upper[i];
    opt.set_lower_bounds(lower);
    opt.set_upper_bounds(upper);
  }

  OptimiserResult result;
  std::vector<double> y(6, 0.0);
  double fy = 0.0;
  try {
    const nlopt::result r = opt.optimize(y, fy);
    switch (r) {
      case nlopt::XTOL_REACHED:
        result.termination = OptimiserTermination::kConvergedXtol;
        result.message = "NLOPT_XTOL_REACHED: parameter steps below xtol";
        break;
      case nlopt::FTOL_REACHED:
        result.termination = OptimiserTermination::kConvergedFtol;
        result.message = "NLOPT_FTOL_REACHED: relative change of f below ftol";
        break;
      case nlopt::MAXEVAL_REACHED:
        result.termination = OptimiserTermination::kMaxEvaluations;
        result.message = Str("NLOPT_MAXEVAL_REACHED: ", options.max_evaluations, " evaluations");
        break;
      case nlopt::SUCCESS:
        result.termination = OptimiserTermination::kConvergedOther;
        result.message =
            "NLOPT_SUCCESS: the method's own stopping test (no further decrease found)";
        break;
      default:
        result.termination = OptimiserTermination::kFailure;
        result.message = Str("NLopt result code ", static_cast<int>(r));
        break;
    }
  } catch (const nlopt::roundoff_limited&) {
    result.termination = OptimiserTermination::kRoundoffLimited;
    result.message = "NLOPT_ROUNDOFF_LIMITED: no progress possible in floating point";
  } catch (const std::exception& e) {
    result.termination = OptimiserTermination::kFailure;
    result.message = Str("NLopt failed: ", e.what());
  }
  result.x = obj.evaluations > 0 ? obj.best_x : x0;
  result.cost = obj.best_cost;
  result.initial_cost = obj.first_cost;
  result.evaluations = obj.evaluations;
  result.seconds = timer.Seconds();
  LogDebug("optimiser ", ToString(options.algorithm), ": ", result.evaluations, " evaluations, f ",
           result.initial_cost, " -> ", result.cost, ", ", result.message);
  return result;
}

}  // namespace lensqc::registration
