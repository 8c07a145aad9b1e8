#include "qc/lens/criteria.h"

#include <cmath>
#include <cstdio>
#include <utility>

namespace lensqc::qc {

Criterion Judge(std::string name, double value, double limit, double uncertainty, size_t count,
                size_t min_count) {
  Criterion c;
  c.name = std::move(name);
  c.value = value;
  c.limit = limit;
  c.uncertainty = uncertainty;
  c.count = count;
  c.min_count = min_count;
  if (count < min_count) {
    c.verdict = Verdict::kIndeterminate;
    c.note = "evaluated over " + std::to_string(count) + ", needs at least " +
             std::to_string(min_count);
  } else if (!std::isfinite(value) || !std::isfinite(uncertainty) || !std::isfinite(limit)) {
    c.verdict = Verdict::kIndeterminate;
    c.note = "no finite value";
  } else if (value > limit + uncertainty) {
    c.verdict = Verdict::kFail;
  } else if (value > limit - uncertainty) {
    c.verdict = Verdict::kIndeterminate;
  } else {
    c.verdict = Verdict::kPass;
  }
  return c;
}

Criterion Unjudged(std::string name, double limit, std::string note) {
  Criterion c;
  c.name = std::move(name);
  c.limit = limit;
  c.verdict = Verdict::kIndeterminate;
  c.note = std::move(note);
  return c;
}

Verdict CombineCriteria(const std::vector<Criterion>& criteria) {
  if (criteria.empty()) return Verdict::kIndeterminate;
  Verdict v = Verdict::kPass;
  for (const Criterion& c : criteria) {
    if (c.verdict == Verdict::kFail || c.verdict == Verdict::kError) return Verdict::kFail;
    if (c.verdict == Verdict::kIndeterminate) v = Verdict::kIndeterminate;
  }
  return v;
}

namespace {
std::string Number(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.4g", v);
  return buffer;
}
}  // namespace

std::string Describe(const Criterion& c) {
  if (!c.note.empty()) return c.name + " not judged: " + c.note;
  const std::string figures = c.name + " " + Number(c.value);
  const std::string band = " (U " + Number(c.uncertainty) + ")";
  switch (c.verdict) {
    case Verdict::kFail: return figures + " exceeds its limit " + Number(c.limit) + band;
    case Verdict::kIndeterminate:
      return figures + " is within U of its limit " + Number(c.limit) + band;
    case Verdict::kPass: return figures + " within its limit " + Number(c.limit) + band;
    case Verdict::kError: return figures + ": error";
  }
  return figures;
}

}  // namespace lensqc::qc
