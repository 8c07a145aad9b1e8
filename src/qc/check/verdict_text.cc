#include "qc/check/verdict_text.h"

#include <cmath>
#include <cstdio>
#include <string_view>

namespace lensqc::qc {
namespace {

bool EndsWith(std::string_view s, std::string_view suffix) {
  return s.size() >= suffix.size() && s.substr(s.size() - suffix.size()) == suffix;
}

struct UnitSuffix {
  const char* suffix;
  const char* unit;
};
constexpr UnitSuffix kUnits[] = {{"_um", "\u00b5m"}, {"_mm", "mm"},       {"_dpt", "D"},
                                 {"_deg", "\u00b0"}, {"_arcmin", "\u2032"}};

// The base names the check's stages give their criteria (check_stages.cc, placement.cc,
// reference_points.cc) and what a person calls them.
struct Label {
  const char* name;
  const char* label;
};
constexpr Label kLabels[] = {
    {"pv_um", "PV"},
    {"rms_um", "RMS"},
    {"mean_sphere_dpt", "mean sphere deviation (P95)"},
    {"cylinder_dpt", "cylinder deviation (P95)"},
    {"axis_deg", "axis error"},
    {"prism_dpt", "prism"},
    {"decentration_mm", "decentration"},
    {"thickness_mm", "thickness error"},
    {"mean_sphere_error_dpt", "mean sphere error"},
    {"cylinder_error_dpt", "cylinder error"},
    {"axis_error_deg", "axis error"},
    {"zone_mean_sphere_error_dpt", "zone mean sphere error"},
    {"zone_cylinder_error_dpt", "zone cylinder error"},
    {"addition_error_dpt", "addition error"},
};

// "12.3 µm", "0.25 D", "1.5°": no space before a degree or minute sign.
std::string WithUnit(double v, const std::string& unit) {
  if (unit.empty()) return ThreeDigits(v);
  const bool angle = unit == "\u00b0" || unit == "\u2032";
  return ThreeDigits(v) + (angle ? "" : " ") + unit;
}

}  // namespace

std::string CriterionUnit(const std::string& name) {
  for (const UnitSuffix& u : kUnits)
    if (EndsWith(name, u.suffix)) return u.unit;
  return "";
}

std::string CriterionLabel(const std::string& name) {
  // A reference point's criteria are "<point>.<base>" ("DRP.axis_error_deg").
  const size_t dot = name.rfind('.');
  const std::string prefix = dot == std::string::npos ? "" : name.substr(0, dot) + " ";
  const std::string base = dot == std::string::npos ? name : name.substr(dot + 1);
  for (const Label& l : kLabels)
    if (base == l.name) return prefix + l.label;
  // The name without its unit suffix (a substring: GCC 12 at -O2 warns, wrongly, of an
  // overflow in the resize() this was).
  std::string words = base;
  for (const UnitSuffix& u : kUnits)
    if (EndsWith(base, u.suffix)) {
      words = base.substr(0, base.size() - std::string_view(u.suffix).size());
      break;
    }
  for (char& c : words)
    if (c == '_') c = ' ';
  return prefix + words;
}

std::string ThreeDigits(double v) {
  if (!std::isfinite(v)) return "n/a";
  char buffer[32];
  if (std::abs(v) >= 100) std::snprintf(buffer, sizeof buffer, "%.0f", v);
  else std::snprintf(buffer, sizeof buffer, "%.3g", v);
  return buffer;
}

std::string CriterionSentence(const Criterion& c) {
  const std::string label = CriterionLabel(c.name), unit = CriterionUnit(c.name);
  const std::string verdict = ToString(c.verdict);
  if (!c.note.empty()) {
    const std::string limit =
        std::isfinite(c.limit) ? " (limit " + WithUnit(c.limit, unit) + ")" : "";
    return label + " not judged" + limit + ": " + c.note + ": " + verdict;
  }
  const bool over = c.value > c.limit;
  const char* band = c.verdict == Verdict::kPass   ? "clear of"
                     : c.verdict == Verdict::kFail ? "beyond"
                                                   : "inside";
  return label + " " + WithUnit(c.value, unit) + (over ? " over " : " within ") +
         WithUnit(c.limit, unit) + ", " + band + " the guard band (U " +
         WithUnit(c.uncertainty, unit) + "): " + verdict;
}

std::vector<std::string> ReasonLines(const std::vector<std::string>& gates,
                                     const std::vector<Criterion>& criteria) {
  std::vector<std::string> lines = gates;
  for (const Criterion& c : criteria)
    if (c.verdict != Verdict::kPass) lines.push_back(CriterionSentence(c));
  if (lines.empty())
    lines.push_back(criteria.size() == 1
                        ? "the one criterion passes, clear of its guard band"
                        : "all " + std::to_string(criteria.size()) +
                              " criteria pass, clear of their guard bands");
  return lines;
}

}  // namespace lensqc::qc
