#include "qc/lens/standards.h"

#include <cmath>

#include "core/errors.h"

namespace lensqc::qc {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr ToleranceKind kAbs = ToleranceKind::kAbsolute;
constexpr ToleranceKind kPct = ToleranceKind::kPercent;
constexpr ToleranceKind kNone = ToleranceKind::kNone;

// ANSI Z80.1-2015 axis by cylinder: none below 0.12 D (the 0.12 D itself is toleranced), then
// +-14, 7, 5, 3, 2 degrees; the standard derives them from the axis error that induces about
// 0.12 D of unwanted cylinder.
const ToleranceTable kAnsiAxis{{{0.12, false, 0, kNone},
                                {0.25, true, 14, kAbs},
                                {0.50, true, 7, kAbs},
                                {0.75, true, 5, kAbs},
                                {1.50, true, 3, kAbs},
                                {kInf, true, 2, kAbs}}};

const ToleranceTable kAnsiAddition{{{4.00, true, 0.12, kAbs}, {kInf, true, 0.18, kAbs}}};

StandardTables AnsiSingleVision() {
  StandardTables t;
  t.name = "ansi-z80.1-2015";
  t.citation = "ANSI Z80.1-2015, single vision and multifocal lenses";
  t.sphere = {{{6.50, true, 0.13, kAbs}, {kInf, true, 2, kPct}}};
  t.cylinder = {
      {kInf, {{{2.00, true, 0.13, kAbs}, {4.50, true, 0.15, kAbs}, {kInf, true, 4, kPct}}}}};
  t.axis_deg = kAnsiAxis;
  t.addition = kAnsiAddition;
  t.unverified = "numbers from public quick-reference summaries of ANSI Z80.1-2015";
  return t;
}

StandardTables AnsiProgressive() {
  StandardTables t;
  t.name = "ansi-z80.1-2015";
  t.citation = "ANSI Z80.1-2015, progressive addition lenses";
  t.sphere = {{{8.00, true, 0.16, kAbs}, {kInf, true, 2, kPct}}};
  t.cylinder = {
      {kInf, {{{2.00, true, 0.16, kAbs}, {3.50, true, 0.18, kAbs}, {kInf, true, 5, kPct}}}}};
  t.axis_deg = kAnsiAxis;
  t.addition = kAnsiAddition;
  t.unverified = "numbers from public quick-reference summaries of ANSI Z80.1-2015";
  return t;
}

StandardTables Iso21987() {
  StandardTables t;
  t.name = "iso-21987-2017";
  t.citation = "ISO 21987:2017, Tables 1 (meridian power, cylinder) and 3 (axis)";
  t.sphere = {{{3, true, 0.12, kAbs},
               {6, true, 0.12, kAbs},
               {9, true, 0.12, kAbs},
               {12, true, 0.18, kAbs},
               {20, true, 0.25, kAbs},
               {kInf, true, 0.37, kAbs}}};
  // Columns: cylinder <= 0.75, <= 4.00, <= 6.00, > 6.00 D; the first row has no entry above 6 D.
  auto row = [](double up_to, double a, double b, double c, double d) {
    CylinderRow r;
    r.meridian_up_to_dpt = up_to;
    r.by_cylinder.steps = {{0.75, true, a, kAbs},
                           {4.00, true, b, kAbs},
                           {6.00, true, c, kAbs},
                           {kInf, true, d, std::isnan(d) ? kNone : kAbs}};
    return r;
  };
  t.cylinder = {row(3, 0.09, 0.12, 0.18, std::nan("")), row(6, 0.12, 0.12, 0.18, 0.25),
                row(9, 0.12, 0.18, 0.18, 0.25),         row(12, 0.12, 0.18, 0.25, 0.25),
                row(20, 0.18, 0.25, 0.25, 0.25),        row(kInf, 0.25, 0.25, 0.37, 0.37)};
  // Table 3 starts at "<= 0.25 D"; like ISO 8980-1, lensqc gives no axis tolerance below
  // 0.125 D (an axis that is practically undefined) - that lower bound is not verified.
  t.axis_deg = {{{0.125, false, 0, kNone},
                 {0.25, true, 16, kAbs},
                 {0.50, true, 9, kAbs},
                 {0.75, true, 6, kAbs},
                 {1.50, true, 4, kAbs},
                 {2.50, true, 3, kAbs},
                 {kInf, true, 2, kAbs}}};
  t.addition = {{{4.00, true, 0.12, kAbs}, {kInf, true, 0.18, kAbs}}};
  t.unverified =
      "Tables 1 and 3 from the public preview; the addition tolerance (ISO 8980-2's) and the "
      "0.125 D lower bound of the axis table are not verified in ISO 21987";
  return t;
}

}  // namespace

const char* ToString(LensType type) {
  return type == LensType::kProgressive ? "progressive" : "single-vision";
}

LensType ParseLensType(const std::string& text) {
  if (text == "single-vision") return LensType::kSingleVision;
  if (text == "progressive") return LensType::kProgressive;
  throw InvalidInputError("--lens-type must be single-vision or progressive, got '" +
                          Excerpt(text) + "'");
}

const char* ToString(Standard standard) {
  return standard == Standard::kIso21987_2017 ? "iso-21987-2017" : "ansi-z80.1-2015";
}

Standard ParseStandard(const std::string& text) {
  if (text == "ansi-z80.1-2015") return Standard::kAnsiZ80_1_2015;
  if (text == "iso-21987-2017") return Standard::kIso21987_2017;
  throw InvalidInputError("--standard must be ansi-z80.1-2015 or iso-21987-2017, got '" +
                          Excerpt(text) + "'");
}

double LookupTolerance(const ToleranceTable& table, double x) {
  const double a = std::abs(x);
  if (!std::isfinite(a)) return std::nan("");
  for (const ToleranceStep& s : table.steps) {
    if (!(s.inclusive ? a <= s.up_to : a < s.up_to)) continue;
    switch (s.kind) {
      case ToleranceKind::kAbsolute:
        return s.tolerance;
      case ToleranceKind::kPercent:
        return s.tolerance / 100.0 * a;
      case ToleranceKind::kNone:
        return std::nan("");
    }
  }
  return std::nan("");
}

double CylinderTolerance(const StandardTables& tables, double meridian_dpt, double cylinder_dpt) {
  const double m = std::abs(meridian_dpt);
  if (!std::isfinite(m)) return std::nan("");
  for (const CylinderRow& row : tables.cylinder)
    if (m <= row.meridian_up_to_dpt) return LookupTolerance(row.by_cylinder, cylinder_dpt);
  return std::nan("");
}

const StandardTables& Tables(Standard standard, LensType type) {
  static const StandardTables ansi_sv = AnsiSingleVision();
  static const StandardTables ansi_pal = AnsiProgressive();
  static const StandardTables iso = Iso21987();
  if (standard == Standard::kIso21987_2017) return iso;
  return type == LensType::kProgressive ? ansi_pal : ansi_sv;
}

}  // namespace lensqc::qc
