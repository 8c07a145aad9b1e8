// The criteria of a verdict and the ISO 14253-1 decision rule, shared by every stage that judges
// something (surface form, power, placement, reference points). A criterion is a magnitude judged
// against a one-sided limit with a guard band; a verdict is a promise, so a criterion that could
// not be evaluated properly (too few points or sites, a value that is not finite, a quantity the
// data cannot determine) is indeterminate with a note, never a pass.
#pragma once

#include <cstddef>
#include <limits>
#include <string>
#include <vector>

#include "core/verdict.h"

namespace lensqc::qc {

// The verdict type is core's (core/verdict.h: the reports draw it too); qc and its callers may
// keep naming it qc::Verdict.
using ::lensqc::Verdict;

// One criterion of the verdict: value against limit with the guard band U.
struct Criterion {
  std::string name;  // the tolerance's option name: "pv_um", "axis_deg", ...
  double value = std::numeric_limits<double>::quiet_NaN();  // the magnitude judged (limit's unit)
  double limit = std::numeric_limits<double>::quiet_NaN();  // tolerance (> 0)
  double uncertainty = 0;  // expanded uncertainty U (k = 2), same unit
  size_t count = 0;        // points or sites the value was evaluated over
  size_t min_count = 1;    // the least count the value needs to be judged
  Verdict verdict = Verdict::kIndeterminate;  // pass: value <= limit - U; fail: value > limit + U
  std::string note;  // why it is indeterminate other than by its guard band; empty otherwise
};

// Applies the decision rule: pass when value <= limit - U, fail when value > limit + U,
// indeterminate in between. Indeterminate with a note when `count` < `min_count` or the value or
// U is not finite.
Criterion Judge(std::string name, double value, double limit, double uncertainty, size_t count,
                size_t min_count);

// A criterion that could not be evaluated at all (kIndeterminate with `note`).
Criterion Unjudged(std::string name, double limit, std::string note);

// The lens's verdict from its criteria: fail if any fails, else indeterminate if any is, else
// pass. No criterion at all is indeterminate: with nothing enabled there is nothing to promise.
Verdict CombineCriteria(const std::vector<Criterion>& criteria);

// A person's sentence for a criterion that did not pass, e.g.
// "PV 12.3 µm exceeds its limit 10 µm by more than U 0.8 µm".
std::string Describe(const Criterion& c);

}  // namespace lensqc::qc
