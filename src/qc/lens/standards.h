// Power tolerances of ophthalmic lens standards, as data: each table is a list of steps read by
// one lookup, so adding or correcting a standard changes numbers, not code paths.
//
// Boundary convention: a step covers the values up to AND INCLUDING its upper bound (`up_to`)
// unless the step says `inclusive = false` (then up to but excluding it); the first step that
// covers |x| gives the tolerance. E.g. ANSI single vision sphere: |F| <= 6.50 D -> +-0.13 D,
// |F| > 6.50 D -> +-2 % of |F|.
//
// Sources (docs/reference-points.md lists them with what was verified):
// - ANSI Z80.1-2015, American National Standard for Ophthalmics - Prescription Ophthalmic
//   Lenses - Recommendations, tables for single vision / multifocal and for progressive lenses,
//   from public quick-reference summaries of the standard.
// - ISO 21987:2017, Ophthalmic optics - Mounted spectacle lenses, Table 1 (meridian power and
//   cylinder) and Table 3 (axis), from the public preview; the addition numbers (+-0.12 D up to
//   4.00 D, +-0.18 D above) are the ones quoted for ISO 8980-2 and were NOT verified in ISO 21987.
#pragma once

#include <limits>
#include <string>
#include <vector>

namespace lensqc::qc {

enum class LensType { kSingleVision, kProgressive };
// "single-vision", "progressive".
const char* ToString(LensType type);
// Parses the --lens-type value; throws InvalidInputError naming the option otherwise.
LensType ParseLensType(const std::string& text);

enum class Standard { kAnsiZ80_1_2015, kIso21987_2017 };
// "ansi-z80.1-2015", "iso-21987-2017".
const char* ToString(Standard standard);
// Parses the --standard value; throws InvalidInputError naming the option otherwise.
Standard ParseStandard(const std::string& text);

enum class ToleranceKind {
  kAbsolute,  // +-tolerance in the table's unit (D or degrees)
  kPercent,   // +-tolerance % of |x|, x the value that selects the step
  kNone,      // no tolerance applies (e.g. the axis of a cylinder below 0.12 D)
};

struct ToleranceStep {
  double up_to = std::numeric_limits<double>::infinity();  // upper bound of |x|
  bool inclusive = true;                                   // the bound itself belongs to this step
  double tolerance = 0;
  ToleranceKind kind = ToleranceKind::kAbsolute;
};

// One table: tolerance as a function of |x| (x a power in D, a cylinder in D, an addition in D).
struct ToleranceTable {
  std::vector<ToleranceStep> steps;  // increasing bounds; the last is infinite
};

// The tolerance (>= 0) for |x|; NaN where the step is kNone or no step covers |x| (a cell the
// standard leaves empty) or x is not finite.
double LookupTolerance(const ToleranceTable& table, double x);

// A cylinder table whose columns (by cylinder) depend on the row of the meridian power.
struct CylinderRow {
  double meridian_up_to_dpt = std::numeric_limits<double>::infinity();  // inclusive
  ToleranceTable by_cylinder;
};

struct StandardTables {
  std::string name;       // as on the command line
  std::string citation;   // the standard's title and tables, for the report
  ToleranceTable sphere;  // by |principal meridian power| (the larger in absolute value), D
  std::vector<CylinderRow> cylinder;  // rows by |meridian power|, columns by cylinder, D
  ToleranceTable axis_deg;            // by cylinder (D), tolerance in degrees
  ToleranceTable addition;            // by addition (D), D; progressive lenses only
  std::string unverified;  // what in these tables was not checked against the standard's text
};

// The tables of `standard` for `type` (ISO 21987 has one set for both).
const StandardTables& Tables(Standard standard, LensType type);

// Cylinder tolerance for a cylinder `cylinder_dpt` in the row of `meridian_dpt`; NaN where the
// table has no entry.
double CylinderTolerance(const StandardTables& tables, double meridian_dpt, double cylinder_dpt);

}  // namespace lensqc::qc
