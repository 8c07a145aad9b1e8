#include "qc/check/figures.h"

#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "core/log.h"  // Str
#include "core/text.h"
#include "core/zernike.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
using R = const CheckResult&;

// ---- the families' instances ----------------------------------------------------------------

// The named terms of the form fit (ZernikeIsNamed), in order: the Zernike family's instances.
std::vector<int> NamedTerms(R r) {
  std::vector<int> out;
  if (!r.form_language.zernike || !r.form_language.iso10110) return out;
  for (int j = 0; j < static_cast<int>(r.form_language.zernike->coefficients.size()); ++j)
    if (ZernikeIsNamed(j)) out.push_back(j);
  return out;
}

const FigureFamily kZernikeTerms{
    "<term>", "each named term of the Zernike fit (piston, tilt_x, ..., defocus, ...)",
    [](R r) {
      std::vector<std::string> names;
      for (int j : NamedTerms(r)) names.push_back(ZernikeKey(j));
      return names;
    }};

const FigureFamily kReferencePoints{
    "<point>", "each reference point of the lens (DRP, NRP, FC, PRP, ...)", [](R r) {
      std::vector<std::string> names;
      if (r.reference_power)
        for (const PointPower& p : r.reference_power->points) names.push_back(p.name);
      return names;
    }};

const FigureFamily kZones{"<zone>", "each judged zone about a reference point (DRP, NRP)",
                          [](R r) {
                            std::vector<std::string> names;
                            if (r.reference_power)
                              for (const ZoneErrors& z : r.reference_power->zones)
                                names.push_back(z.name);
                            return names;
                          }};

double Term(R r, size_t i) {
  return r.form_language.zernike->coefficients[static_cast<size_t>(NamedTerms(r)[i])];
}
const PointPower& Point(R r, size_t i) { return r.reference_power->points[i]; }
// A point's measured figure: NaN where its fit failed (its design figures stay).
double Measured(R r, size_t i, double v) { return Point(r, i).fitted ? v : kNaN; }
const ZoneErrors& Zone(R r, size_t i) { return r.reference_power->zones[i]; }

bool HasForm(R r) { return r.form_language.zernike && r.form_language.iso10110; }
bool HasReferencePoints(R r) { return r.reference_power.has_value(); }
bool HasPlacement(R r) { return r.lens_placement.has_value(); }
bool HasLensPower(R r) { return r.lens_power.has_value(); }
// The made lens at the DRP against the prescription: NaN without --rx or a made power there.
const PowerComparison* LensAtDrp(R r) {
  const LensPointReading* p = r.lens_power->Find("DRP");
  return p && p->made_vs_rx ? &*p->made_vs_rx : nullptr;
}
template <double PowerComparison::*figure>
double LensDrp(R r) {
  const PowerComparison* c = LensAtDrp(r);
  return c ? c->*figure : kNaN;
}
// A placement figure of `r`: NaN where the fit could not determine it.
template <PlacementFigure Placement::*figure>
double Placed(R r) {
  const PlacementFigure& f = (*r.lens_placement).*figure;
  return f.determined ? f.value : kNaN;
}

// Shorthands for the rows' offers.
constexpr unsigned kColumn = kInHistoryColumn;
constexpr unsigned kLens = kInLensFigures | kInTrend;  // every lens-level figure is a criterion
constexpr unsigned kKey = kInHistoryColumn | kInSummary | kInIndex | kInTrend | kInStationLine;

// A lens-level scalar.
FigureSpec Lens(std::string_view name, std::string_view unit, std::string_view meaning,
                double (*value)(R), bool (*present)(R)) {
  return {name, unit, 3, {}, meaning, FigureKind::kReal, kLens, {}, value, present};
}
// A family's row.
FigureSpec Each(std::string_view name, std::string_view unit, std::string_view meaning,
                const FigureFamily& family, double (*value)(R, size_t),
                FigureKind kind = FigureKind::kReal) {
  FigureSpec f{name, unit, 3, {}, meaning, kind, kLens, {}};
  f.family = &family;
  f.instance_value = value;
  return f;
}

std::vector<FigureSpec> MakeTable() {
  const auto um = "\u00b5m";
  std::vector<FigureSpec> t = {
      // The figures every check has: the history's columns and the summaries' fixed columns.
      {"rms_um", um, 3, "RMS", "RMS of the normal deviation over the aperture, outliers excluded",
       FigureKind::kReal, kKey, "rms_um", [](R r) { return r.deviation.rms_um; }},
      {"pv_um", um, 3, "PV", "peak-to-valley of the normal deviation over the aperture, outliers "
       "excluded", FigureKind::kReal, kKey, "pv_um", [](R r) { return r.deviation.pv_um; }},
      {"min_um", um, 3, "min", "least normal deviation over the aperture, outliers excluded",
       FigureKind::kReal, kColumn, {}, [](R r) { return r.deviation.min_um; }},
      {"max_um", um, 3, "max", "largest normal deviation over the aperture, outliers excluded",
       FigureKind::kReal, kColumn, {}, [](R r) { return r.deviation.max_um; }},
      {"mean_sphere_p95_dpt", "D", 3, "mean sphere dev. P95",
       "95th percentile of the absolute mean sphere power deviation over the power sites",
       FigureKind::kReal, kKey, "mean_sphere_dpt",
       [](R r) { return r.power.stats.mean_sphere.p95_abs_dpt; }},
      {"cylinder_p95_dpt", "D", 3, "cylinder dev. P95",
       "95th percentile of the cylinder power deviation (power-vector difference as a cylinder) "
       "over the power sites", FigureKind::kReal, kKey, "cylinder_dpt",
       [](R r) { return r.power.stats.cylinder.p95_abs_dpt; }},
      {"outliers", "", 0, "outliers", "measured points flagged as outliers and left out",
       FigureKind::kCount, kColumn | kInSummary | kInIndex, {},
       [](R r) { return static_cast<double>(r.outliers); }, EveryCheck},
      {"points_used", "", 0, "points", "measured points in the statistics (in the aperture, on "
       "the design, not outliers)", FigureKind::kCount, kColumn | kInSummary | kInIndex, {},
       [](R r) { return static_cast<double>(r.points_used); }, EveryCheck},
      {"points_read", "", 0, "points read", "points read from the measurement file",
       FigureKind::kCount, kColumn | kInSummary, {},
       [](R r) { return static_cast<double>(r.points_read); }, EveryCheck},
      {"check_seconds", "s", 2, "time", "seconds the check took (reading to verdict, without "
       "writing the outputs)", FigureKind::kReal, kColumn | kInSummary | kInIndex, {},
       [](R r) { return r.seconds; }, EveryCheck},
      // The lens-level figures (CheckFigureColumns), in the order they are listed: form language.
      Each("zernike_<term>_um", um, "coefficient of the Zernike term in the fit of the "
           "deviation (ANSI Z80.28, orthonormal on the unit disc)", kZernikeTerms, Term),
      Lens("zernike_residual_rms_um", um, "RMS of the form deviation left by the Zernike fit",
           [](R r) { return r.form_language.zernike->residual_rms; }, HasForm),
      Lens("zernike_radius_mm", "mm", "radius of the Zernike fit's unit disc",
           [](R r) { return r.form_language.zernike->radius_mm; }, HasForm),
      Lens("iso10110_sagitta_error_um", um, "ISO 10110-5 sagitta error A (signed)",
           [](R r) { return r.form_language.iso10110->sagitta_error_um; }, HasForm),
      Lens("iso10110_irregularity_um", um, "ISO 10110-5 irregularity B (PV)",
           [](R r) { return r.form_language.iso10110->irregularity_pv_um; }, HasForm),
      Lens("iso10110_rotational_irregularity_um", um,
           "ISO 10110-5 rotationally symmetric irregularity C (PV)",
           [](R r) { return r.form_language.iso10110->rotational_irregularity_pv_um; }, HasForm),
      Lens("iso10110_rmst_um", um, "ISO 10110-5 RMSt (RMS after piston and tilt)",
           [](R r) { return r.form_language.iso10110->rms_total_um; }, HasForm),
      Lens("iso10110_rmsi_um", um, "ISO 10110-5 RMSi (RMS after the best-fit sphere)",
           [](R r) { return r.form_language.iso10110->rms_irregularity_um; }, HasForm),
      Lens("iso10110_rmsa_um", um,
           "ISO 10110-5 RMSa (RMS of the non-rotationally-symmetric irregularity)",
           [](R r) { return r.form_language.iso10110->rms_asymmetric_um; }, HasForm),
      // Power at the reference points: per point, then the addition, then per zone.
      Each("<point>.x_mm", "mm", "the point's x (design frame)", kReferencePoints,
           [](R r, size_t i) { return Point(r, i).xy_mm.x(); }),
      Each("<point>.y_mm", "mm", "the point's y (design frame)", kReferencePoints,
           [](R r, size_t i) { return Point(r, i).xy_mm.y(); }),
      Each("<point>.design_mean_sphere_dpt", "D", "design mean sphere power at the point",
           kReferencePoints, [](R r, size_t i) { return Point(r, i).design.mean_sphere_dpt; }),
      Each("<point>.measured_mean_sphere_dpt", "D", "measured mean sphere power at the point",
           kReferencePoints,
           [](R r, size_t i) { return Measured(r, i, Point(r, i).measured.mean_sphere_dpt); }),
      Each("<point>.mean_sphere_error_dpt", "D", "measured minus design mean sphere power",
           kReferencePoints, [](R r, size_t i) {
             return Measured(r, i, Point(r, i).error.mean_sphere_error_dpt);
           }),
      Each("<point>.design_cylinder_dpt", "D", "design cylinder power at the point",
           kReferencePoints, [](R r, size_t i) { return Point(r, i).design.cylinder_dpt; }),
      Each("<point>.measured_cylinder_dpt", "D", "measured cylinder power at the point",
           kReferencePoints,
           [](R r, size_t i) { return Measured(r, i, Point(r, i).measured.cylinder_dpt); }),
      Each("<point>.cylinder_error_dpt", "D", "cylinder power error (power-vector difference, "
           "noise-debiased)", kReferencePoints,
           [](R r, size_t i) { return Measured(r, i, Point(r, i).error.cylinder_error_dpt); }),
      Each("<point>.axis_deg", "\u00b0", "measured cylinder axis (TABO)", kReferencePoints,
           [](R r, size_t i) { return Measured(r, i, Point(r, i).measured.axis_deg); }),
      Each("<point>.axis_error_deg", "\u00b0", "measured minus design cylinder axis",
           kReferencePoints,
           [](R r, size_t i) { return Measured(r, i, Point(r, i).axis_error_deg); }),
      Each("<point>.j0_error_dpt", "D", "J0 power-vector error", kReferencePoints,
           [](R r, size_t i) { return Measured(r, i, Point(r, i).error.delta.j0_dpt); }),
      Each("<point>.j45_error_dpt", "D", "J45 power-vector error", kReferencePoints,
           [](R r, size_t i) { return Measured(r, i, Point(r, i).error.delta.j45_dpt); }),
      Each("<point>.count", "", "measured points in the point's fit disc", kReferencePoints,
           [](R r, size_t i) { return static_cast<double>(Point(r, i).count); },
           FigureKind::kCount),
      Lens("addition_error_dpt", "D", "measured minus design addition (NRP minus DRP mean "
           "sphere error)", [](R r) { return r.reference_power->addition_error_dpt; },
           HasReferencePoints),
      Each("<zone>.zone_max_abs_mean_sphere_error_dpt", "D",
           "largest absolute mean sphere power error in the zone", kZones,
           [](R r, size_t i) { return Zone(r, i).max_abs_mean_sphere_error_dpt; }),
      Each("<zone>.zone_max_cylinder_error_dpt", "D", "largest cylinder power error in the zone",
           kZones, [](R r, size_t i) { return Zone(r, i).max_cylinder_error_dpt; }),
      Each("<zone>.zone_count", "", "power sites in the zone", kZones,
           [](R r, size_t i) { return static_cast<double>(Zone(r, i).count); },
           FigureKind::kCount),
      // The lens's power from both surfaces (issue 29): the made lens against --rx.
      Lens("lens_drp_sphere_error_dpt", "D", "lens sphere at the DRP minus the rx's (minus form)",
           LensDrp<&PowerComparison::sphere_error_dpt>, HasLensPower),
      Lens("lens_drp_cylinder_error_dpt", "D", "lens cylinder at the DRP minus the rx's (minus)",
           LensDrp<&PowerComparison::cylinder_error_dpt>, HasLensPower),
      Lens("lens_drp_axis_error_deg", "\u00b0", "lens axis at the DRP minus the rx's (TABO)",
           LensDrp<&PowerComparison::axis_error_deg>, HasLensPower),
      Lens("lens_addition_error_dpt", "D", "lens addition (NRP - DRP mean sphere) minus the rx's",
           [](R r) { return r.lens_power->addition_error_dpt; }, HasLensPower),
      Lens("lens_prism_dpt", "D", "the lens's prism at the PRP (both surfaces' normals)",
           [](R r) { return r.lens_power->prp_prism ? r.lens_power->prp_prism->prism_dpt : kNaN; },
           HasLensPower),
      // Placement against the fixture, and the probe radius the points fit best.
      Lens("placement_axis_error_deg", "\u00b0",
           "twist of the made surface about the design's z, counter-clockwise from +z",
           Placed<&Placement::axis_error_deg>, HasPlacement),
      Lens("placement_decentration_x_mm", "mm",
           "decentration of the made surface, x (design frame)",
           Placed<&Placement::decentration_x_mm>, HasPlacement),
      Lens("placement_decentration_y_mm", "mm",
           "decentration of the made surface, y (design frame)",
           Placed<&Placement::decentration_y_mm>, HasPlacement),
      Lens("placement_thickness_error_mm", "mm",
           "made minus design z at the prism reference point (+: more material)",
           Placed<&Placement::thickness_error_mm>, HasPlacement),
      Lens("placement_prism_dpt", "D",
           "prism at the prism reference point, 100 (n - 1) tan(tilt between the normals)",
           Placed<&Placement::prism_dpt>, HasPlacement),
      Lens("placement_prism_base_deg", "\u00b0",
           "prism base direction, towards the thicker edge (TABO)",
           Placed<&Placement::prism_base_deg>, HasPlacement),
      Lens("probe_radius_fit_mm", "mm", "probe ball radius the measured centres fit best",
           [](R r) { return r.probe_radius_fit->radius_mm; },
           [](R r) { return r.probe_radius_fit && r.probe_radius_fit->converged; }),
  };
  return t;
}


}  // namespace

std::string FigureOfferedText(const FigureSpec& f) {
  std::vector<std::string> where;
  if (f.Offered(kInHistoryColumn)) where.push_back("history column");
  if (f.Offered(kInLensFigures)) where.push_back("history figures_json, summary (figures)");
  if (f.Offered(kInSummary)) where.push_back("summary.csv/json");
  if (f.Offered(kInIndex)) where.push_back("batch index");
  if (f.Offered(kInTrend))
    where.push_back(f.tolerance.empty() ? std::string("trend")
                                        : Str("trend (limit: tolerance `", f.tolerance, "`)"));
  if (f.Offered(kInStationLine)) where.push_back("watch line");
  std::string out;
  for (const std::string& w : where) out += (out.empty() ? "" : ", ") + w;
  return out;
}

bool EveryCheck(const CheckResult&) { return true; }

bool FigureSpec::InEveryRow() const { return present == &EveryCheck; }

std::string FigureSpec::Heading() const {
  return unit.empty() ? std::string(label) : Str(label, " (", unit, ")");
}

const std::vector<FigureSpec>& ResultFigureTable() {
  static const std::vector<FigureSpec> table = MakeTable();
  return table;
}

std::vector<const FigureSpec*> FiguresOffered(FigureOffer where) {
  std::vector<const FigureSpec*> out;
  for (const FigureSpec& f : ResultFigureTable())
    if (f.Offered(where)) out.push_back(&f);
  return out;
}

const FigureSpec* FindFigure(std::string_view name) {
  for (const FigureSpec& f : ResultFigureTable())
    if (f.name == name) return &f;
  return nullptr;
}

double FigureValue(const FigureSpec& f, const CheckResult& r) {
  if (!f.value) return kNaN;
  if (f.present) return f.present(r) ? f.value(r) : kNaN;
  return r.verdict == Verdict::kError ? kNaN : f.value(r);
}

std::string FigureNameList(FigureOffer where) {
  std::string out;
  for (const FigureSpec* f : FiguresOffered(where))
    out += (out.empty() ? "" : ", ") + std::string(f->name);
  return out;
}

std::vector<std::pair<std::string, double>> CheckFigureColumns(const CheckResult& r) {
  std::vector<std::pair<std::string, double>> out;
  const std::vector<FigureSpec>& table = ResultFigureTable();
  for (size_t k = 0; k < table.size(); ++k) {
    const FigureSpec& f = table[k];
    if (!f.Offered(kInLensFigures)) continue;
    if (!f.family) {
      if (f.present && !f.present(r)) continue;  // the stage did not run: no such figure
      out.emplace_back(std::string(f.name), f.value(r));
      continue;
    }
    // A family: its consecutive rows, instance by instance ("DRP.x_mm", "DRP.y_mm", ...,
    // "NRP.x_mm", ...), so that an instance's figures stay together in the summary's columns.
    size_t end = k;
    while (end < table.size() && table[end].family == f.family) ++end;
    const std::vector<std::string> instances = f.family->instances(r);
    const std::string placeholder(f.family->placeholder);
    for (size_t i = 0; i < instances.size(); ++i)
      for (size_t m = k; m < end; ++m) {
        std::string name(table[m].name);
        name.replace(name.find(placeholder), placeholder.size(), instances[i]);
        out.emplace_back(std::move(name), table[m].instance_value(r, i));
      }
    k = end - 1;
  }
  return out;
}

namespace {

// The history columns, once: a row's figures are looked up for every row a history reads.
const std::vector<const FigureSpec*>& HistoryColumnFigures() {
  static const std::vector<const FigureSpec*> columns = FiguresOffered(kInHistoryColumn);
  return columns;
}

}  // namespace

FigureValues::FigureValues() {
  for (const FigureSpec* f : HistoryColumnFigures())
    values_.push_back(f->InEveryRow() || f->kind == FigureKind::kCount ? 0.0 : kNaN);
}

size_t FigureValues::IndexOf(std::string_view name) const {
  const std::vector<const FigureSpec*>& columns = HistoryColumnFigures();
  for (size_t i = 0; i < columns.size(); ++i)
    if (columns[i]->name == name) return i;
  throw std::logic_error(Str("figures table: '", name, "' is not a history column"));
}

double FigureValues::Get(std::string_view name) const { return values_[IndexOf(name)]; }

void FigureValues::Set(std::string_view name, double value) { values_[IndexOf(name)] = value; }

FigureValues HistoryFigureValues(const CheckResult& r) {
  FigureValues v;
  for (const FigureSpec* f : FiguresOffered(kInHistoryColumn)) v.Set(f->name, FigureValue(*f, r));
  return v;
}

}  // namespace lensqc::qc
