// report.png, report.pdf, result.json and deviations.csv of a check.
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cmath>
#include <ctime>
#include <functional>
#include <future>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <string_view>
#include <thread>

#include "core/atomic_file.h"
#include "core/clock.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "core/timer.h"
#include "metrology/triangulate.h"
#include "qc/check/check.h"
#include "qc/check/check_output.h"
#include "qc/check/check_stages.h"
#include "qc/check/deviations_file.h"
#include "qc/check/form_json.h"
#include "qc/lens/placement.h"
#include "qc/lens/reference_points.h"
#include "qc/check/verdict_text.h"
#include "qc/lens/json_io.h"
#include "qc/check/options.h"
#include "registration/thinning.h"
#include "reports/csv.h"
#include "reports/page.h"
#include "reports/pdf.h"
#include "reports/png.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// The page prints powers to 0.001 D: the iso-lines' noise is at least that, so a noise-free
// measurement (an exact sphere's jet-fit edge effects, 0.0005 D) gets no lines.
constexpr double kPowerLeastCountDpt = 0.001;



// Every option by its canonical name, from the options table (so nothing is left out).
nlohmann::json OptionsJson(const CheckOptions& o) { return CheckOptionsToJson(o); }

// result.json "power": the statistics of each power quantity's deviation (mean sphere, cylinder)
// under the same names, "<quantity>_<figure>_dpt".
nlohmann::json PowerJson(const CheckResult& r) {
  nlohmann::json j = {
      {"refractive_index", r.options.refractive_index},
      {"count", r.power.stats.count},
      {"cylinder_deviation", "magnitude of the power-vector (J0, J45) difference, as a cylinder"},
      {"fit_radius_mm", r.options.power_radius_mm},
      {"sites", r.power.sites}};
  const PowerStats& noise = r.uncertainty.noise_power;
  const std::pair<const char*, const PowerSummary*> quantities[] = {
      {"mean_sphere", &r.power.stats.mean_sphere}, {"cylinder", &r.power.stats.cylinder}};
  const PowerSummary* noise_of[] = {&noise.mean_sphere, &noise.cylinder};
  for (size_t q = 0; q < 2; ++q) {
    const std::string name = quantities[q].first;
    const PowerSummary& s = *quantities[q].second;
    j[name + "_max_abs_dpt"] = Num(s.max_abs_dpt);
    j[name + "_rms_dpt"] = Num(s.rms_dpt);
    j[name + "_mean_dpt"] = Num(s.mean_dpt);
    j[name + "_p95_dpt"] = Num(s.p95_abs_dpt);
    // What a lens with no power error shows at this noise (computed where a power criterion did
    // not pass; null otherwise): issue 33.2.
    j["noise_only_" + name + "_p95_dpt"] = Num(noise_of[q]->p95_abs_dpt);
  }
  return j;
}

nlohmann::json ResultJson(const CheckResult& r) {
  const auto& reg = r.registration;
  nlohmann::json stages = nlohmann::json::array();
  for (const auto& s : reg.stages)
    stages.push_back({{"name", s.name},
                      {"converged", s.converged},
                      {"termination", s.termination},
                      {"evaluations", s.evaluations},
                      {"evaluations_per_level", s.evaluations_per_level},
                      {"cost", Num(s.cost)},
                      {"cost_units", s.cost_units},
                      {"residual_rms_um", Num(s.residual_rms_um)},
                      {"seconds", s.seconds},
                      {"design_from_measurement", RigidJson(s.design_from_measurement)}});
  int evaluations = 0;
  for (const auto& s : reg.stages) evaluations += s.evaluations;
  nlohmann::json undetermined = nlohmann::json::array();
  for (const auto& u : reg.undetermined) undetermined.push_back(u.description);
  nlohmann::json u = nlohmann::json::array();
  for (int i = 0; i < 6; ++i) u.push_back(Num(reg.standard_uncertainty(i)));
  nlohmann::json criteria = nlohmann::json::array();
  for (const auto& c : r.criteria)
    criteria.push_back({{"name", c.name},
                        {"value", Num(c.value)},
                        {"limit", Num(c.limit)},
                        {"uncertainty", Num(c.uncertainty)},
                        {"count", c.count},
                        {"min_count", c.min_count},
                        {"verdict", ToString(c.verdict)},
                        {"note", c.note.empty() ? nlohmann::json() : nlohmann::json(c.note)}});
  nlohmann::json timing = nlohmann::json::object();
  for (const auto& [name, sec] : r.stage_seconds) timing[name] = sec;
  return {
      {"lensqc_version", LENSQC_VERSION},
      {"lens_id", r.lens_id},
      {"checked_at", UtcNowIso()},
      {"design", {{"path", r.options.design_path.string()}, {"sha256", r.design_sha256},
                  {"face", r.face_index}}},
      {"measurement",
       {{"path", r.options.measured_path.string()},
        {"sha256", r.measurement_sha256},
        {"points_read", r.points_read},
        {"points_used", r.points_used},
        {"outliers", r.outliers},
        {"outside_aperture", r.outside_aperture},
        {"off_design", r.off_design},
        {"probe_radius_mm", r.options.probe_radius_mm}}},
      {"registration",
       {{"design_from_measurement", RigidJson(reg.design_from_measurement)},
        {"converged", reg.converged},
        {"termination", reg.termination},
        {"evaluations", evaluations},
        {"seconds", reg.seconds},
        {"residual_rms_um", Num(reg.residual_rms_um)},
        {"overlap_fraction", Num(reg.overlap_fraction)},
        {"stages", stages},
        {"undetermined_directions", undetermined},
        {"standard_uncertainty_urad_um", u},
        {"decentration_mm", {r.placement.decentration_mm.x(), r.placement.decentration_mm.y()}},
        {"tilt_arcmin", r.placement.tilt_arcmin},
        {"rotation_about_axis_deg", r.placement.rotation_about_axis_deg}}},
      {"coverage",
       {{"aperture_mm", Num(r.coverage.aperture_mm)},
        {"aperture_source", r.coverage.aperture_source},
        {"aperture_area_mm2", Num(r.coverage.aperture_area_mm2)},
        {"covered_area_mm2", Num(r.coverage.covered_area_mm2)},
        {"covered_fraction", Num(r.coverage.fraction)},
        {"spacing_mm", Num(r.coverage.spacing_mm)},
        {"min_fraction", Num(r.coverage.min_fraction)},
        {"sufficient", r.coverage.sufficient}}},
      {"outside_judged_area",
       {{"points", r.outside.count},
        {"max_abs_deviation_um", Num(r.outside.max_abs_deviation_um)},
        {"pv_all_points_um", Num(r.outside.pv_all_um)},
        {"warning", r.outside.warning.empty() ? nlohmann::json() : nlohmann::json(r.outside.warning)}}},
      {"plausibility",
       {{"plausible", r.plausibility.plausible},
        {"on_design_fraction", Num(r.plausibility.on_design_fraction)},
        {"origin_offset_mm", Num(r.plausibility.origin_offset_mm)},
        {"origin_limit_mm", Num(r.plausibility.origin_limit_mm)},
        {"reason", r.plausibility.reason}}},
      {"deviation",
       {{"count", r.deviation.count},
        {"rms_um", Num(r.deviation.rms_um)},
        {"pv_um", Num(r.deviation.pv_um)},
        {"mean_um", Num(r.deviation.mean_um)},
        {"std_um", Num(r.deviation.std_um)},
        {"min_um", Num(r.deviation.min_um)},
        {"max_um", Num(r.deviation.max_um)},
        {"p95_abs_um", Num(r.deviation.p95_abs_um)},
        {"noise_um", Num(r.uncertainty.noise_um)}}},
      {"form",
       {{"sagitta_error_um", Num(r.form.sagitta_error_um)},
        {"irregularity_pv_um", Num(r.form.irregularity_pv_um)},
        {"irregularity_rms_um", Num(r.form.irregularity_rms_um)},
        {"aperture_radius_mm", Num(r.form.aperture_radius_mm)}}},
      {"power", PowerJson(r)},
      {"uncertainty",
       {{"form_U_um", Num(r.uncertainty.pv_um)},
        {"pv_U_um", Num(r.uncertainty.pv_um)},
        {"rms_U_um", Num(r.uncertainty.rms_um)},
        {"power_U_dpt", Num(r.uncertainty.power_dpt)},
        {"noise_um", Num(r.uncertainty.noise_um)},
        {"registration_u_um", Num(r.uncertainty.registration_um)}}},
      {"criteria", criteria},
      {"verdict", ToString(r.verdict)},
      {"reason", r.reason},
      {"warnings", r.warnings},
      {"seconds", r.seconds},
      {"timing_seconds", timing},
      {"options", OptionsJson(r.options)},
  };
}

// What result.json says of the correction surface: where, whether written, and why not.
nlohmann::json CorrectionJson(const CorrectionFile& c) {
  nlohmann::json j = {{"path", c.path.string()}, {"written", c.text.has_value()}};
  if (!c.text) {
    j["note"] = c.note;
    return j;
  }
  j["columns"] = c.grid.grid.columns;
  j["rows"] = c.grid.grid.rows;
  j["step_mm"] = c.grid.grid.columns > 1 ? c.grid.grid.width_mm / (c.grid.grid.columns - 1) : 0.0;
  j["known_nodes"] = c.grid.known_nodes;
  j["beyond_fit_radius_nodes"] = c.grid.outside_radius_nodes;
  j["unmeasured_nodes"] = c.grid.unmeasured_nodes;
  j["off_design_nodes"] = c.grid.off_design_nodes;
  j["max_abs_correction_um"] = Num(c.grid.max_abs_correction_um);
  return j;
}

// The result with the lens-level stages' objects: form language, reference points; the
// correction surface when one was asked for.
nlohmann::json FullResultJson(const CheckResult& r, const CorrectionFile* correction) {
  nlohmann::json j = ResultJson(r);
  if (correction) j["correction"] = CorrectionJson(*correction);
  j["form"]["zernike"] = r.form_language.zernike ? ZernikeJson(*r.form_language.zernike) : nlohmann::json();
  j["form"]["iso10110_5"] = r.form_language.iso10110 ? Iso10110Json(*r.form_language.iso10110) : nlohmann::json();
  if (!r.form_language.note.empty()) j["form"]["note"] = r.form_language.note;
  j["reference_points"] = r.reference_power ? ReferencePointsJson(*r.reference_power) : nlohmann::json();
  j["lens_power"] = r.lens_power ? LensPowerJson(*r.lens_power) : nlohmann::json();
  j["job"] = r.job ? JobJson(*r.job) : nlohmann::json();
  j["placement"] = r.lens_placement ? PlacementJson(*r.lens_placement) : nlohmann::json();
  j["probe_radius"] = r.probe_radius_fit ? ProbeRadiusJson(*r.probe_radius_fit) : nlohmann::json();
  return j;
}

std::string Short(const std::string& hash) { return hash.substr(0, 12); }

// The report's statistics panel: the deviation figures over the aperture, without outliers.
reports::TextPanel StatisticsPanel(const CheckResult& r) {
  const DeviationStats& s = r.deviation;
  reports::TextPanel stats{"statistics (aperture, without outliers)", {}};
  stats.rows = {
      {"points used / read", Str(r.points_used, " / ", r.points_read)},
      {"aperture covered", Fixed(100.0 * r.coverage.fraction, 1) + " % of " +
                               (r.job && r.job->outline
                                    ? std::string("the edged lens")
                                    : Fixed(r.coverage.aperture_mm, 1) + " mm") +
                               " (" + Fixed(r.coverage.covered_area_mm2, 0) + " mm\u00b2)"},
      {"outliers excluded", Str(r.outliers)},
      {"RMS", Fixed(s.rms_um, 3) + " \u00b5m"},
      {"PV", Fixed(s.pv_um, 3) + " \u00b5m"},
      {"mean / std", Fixed(s.mean_um, 3) + " / " + Fixed(s.std_um, 3) + " \u00b5m"},
      {"min / max", Fixed(s.min_um, 3) + " / " + Fixed(s.max_um, 3) + " \u00b5m"},
      {"95 % of |d| below", Fixed(s.p95_abs_um, 3) + " \u00b5m"},
      {"sagitta error", Fixed(r.form.sagitta_error_um, 3) + " \u00b5m"},
      {"irregularity PV / RMS", Fixed(r.form.irregularity_pv_um, 3) + " / " +
                                    Fixed(r.form.irregularity_rms_um, 3) + " \u00b5m"},
      {"mean sphere dev. P95 / max", Fixed(r.power.stats.mean_sphere.p95_abs_dpt, 3) + " / " +
                                         Fixed(r.power.stats.mean_sphere.max_abs_dpt, 3) + " D"},
      {"cylinder dev. P95 / max", Fixed(r.power.stats.cylinder.p95_abs_dpt, 3) + " / " +
                                      Fixed(r.power.stats.cylinder.max_abs_dpt, 3) + " D"},
      {"noise (1 sigma)", Fixed(r.uncertainty.noise_um, 3) + " \u00b5m"},
      {"guard band U: PV / RMS",
       Fixed(r.uncertainty.pv_um, 3) + " / " + Fixed(r.uncertainty.rms_um, 3) + " \u00b5m"},
      {"guard band U: power", Fixed(r.uncertainty.power_dpt, 3) + " D"}};
  return stats;
}

// The registration panel: convergence, each stage's cost, and the placement it found.
reports::TextPanel RegistrationPanel(const CheckResult& r) {
  const auto& reg = r.registration;
  reports::TextPanel regp{"registration (design_from_measurement)", {}};
  regp.rows.push_back({"converged", reg.converged ? "yes" : ("no: " + reg.termination)});
  // The stages fit every point (a robust kernel weighs the outliers down); only the final fit,
  // after the outliers are flagged, leaves them out: the two RMS figures say which they are.
  for (const auto& st : reg.stages)
    regp.rows.push_back(
        {st.name, Str("RMS ", Fixed(st.residual_rms_um, 3), " \u00b5m with outliers; ",
                      st.evaluations, " evals, ", Fixed(st.seconds, 3), " s")});
  regp.rows.push_back(
      {"final fit RMS", Str(Fixed(reg.residual_rms_um, 3), " \u00b5m without outliers (",
                            r.outliers, " left out)")});
  regp.rows.push_back({"decentration", Fixed(r.placement.decentration_mm.x(), 3) + ", " +
                                           Fixed(r.placement.decentration_mm.y(), 3) + " mm"});
  regp.rows.push_back({"tilt", Fixed(r.placement.tilt_arcmin, 2) + " arcmin"});
  // About a lens's axis of symmetry the fit cannot tell a rotation: the angle found is the
  // start's, not a measurement.
  bool rotation_free = false;
  for (const registration::UndeterminedDirection& d : reg.undetermined)
    rotation_free |= d.is_rotation && std::abs(d.axis_direction.z()) > 0.9;
  // Without a fixture the pose is how the lens lay on the machine, not a property of the lens
  // (issue 33.7); under a fixture it is judged against the fixture's (the placement criteria).
  const char* how = r.options.fixture_path.empty() ? " (how the lens lay on the machine)" : "";
  regp.rows.push_back({"rotation about axis",
                       rotation_free ? std::string("undetermined (symmetric design, held)")
                                     : Fixed(r.placement.rotation_about_axis_deg, 3) + "\u00b0" + how});
  regp.rows.push_back({"undetermined directions", Str(reg.undetermined.size(),
                                                      reg.undetermined.empty() ? "" : " (held)")});
  regp.rows.push_back({"check time", Fixed(r.seconds, 3) + " s"});
  return regp;
}

// Which of the criteria judge against lensqc's own default limits rather than limits the user
// set (options, tolerances, command line), in words; empty: none (issue 33.7: say where a limit
// comes from).
std::string DefaultLimitsNote(const CheckResult& r) {
  // The placement defaults are ANSI Z80.1's (axis table, 0.33 prism, 0.3 mm, 1 mm); these four
  // are lensqc's.
  static const std::set<std::string> own = {"pv_um", "rms_um", "mean_sphere_dpt", "cylinder_dpt"};
  const CheckOptions defaults;
  std::vector<std::string> names;
  for (const auto& c : r.criteria) {
    const OptionSpec* spec = own.count(c.name) ? FindOption(c.name) : nullptr;
    if (spec && OptionToText(r.options, *spec) == OptionToText(defaults, *spec))
      names.push_back(CriterionLabel(c.name));
  }
  if (names.empty()) return "";
  std::string list;
  for (size_t i = 0; i < names.size(); ++i) list += (i ? ", " : "") + names[i];
  return Str(list, ": lensqc's default limits, not a standard's (docs/check.md#default-limits); ",
             "a lab sets its own with --tolerances");
}

// The verdict panel: every criterion against its limit and guard band, and the warnings.
reports::TextPanel CriteriaPanel(const CheckResult& r) {
  reports::TextPanel crit{"verdict: " + std::string(ToString(r.verdict)), {}};
  // A criterion named for the reader as the batch index names it (qc/check/verdict_text.h):
  // "PV, \u00b5m", "mean sphere deviation (P95), D".
  auto label = [](const std::string& name) {
    const std::string unit = CriterionUnit(name);
    return CriterionLabel(name) + (unit.empty() ? "" : ", " + unit);
  };
  for (const auto& c : r.criteria)
    crit.rows.push_back({label(c.name), Str(Fixed(c.value, 3), " vs ", Fixed(c.limit, 3), " (U ",
                                            Fixed(c.uncertainty, 3), "): ", ToString(c.verdict))});
  crit.rows.push_back({"rule (ISO 14253-1)", "v<=L-U pass, v>L+U fail"});
  if (const std::string d = DefaultLimitsNote(r); !d.empty()) crit.rows.push_back({"limits", d});
  if (!r.reference_power)
    crit.rows.push_back({"reference points",
                         "none given: the powers at the DRP, NRP and PRP are not judged "
                         "(--reference-points FILE, docs/reference-points.md)"});
  for (const auto& w : r.warnings) crit.rows.push_back({"warning", w});  // wrapped, whole
  return crit;
}

// The report maps' geometry: the compensated points on the design (design frame), triangulated.
// Above kMaxMapPoints of them the maps are drawn from every k-th: a page's map is at most 400
// pixels square, some 126 000 over the lens's disc, so 150 000 points are one or more a pixel
// (triangulating a million points took 1.8 s, 200 000 0.22 s); the scales, the histogram and the
// outlier marks use them all.
struct MapPoints {
  std::vector<size_t> all;    // the points on the design
  std::vector<size_t> drawn;  // the maps' vertices: all of them, or every stride-th
  size_t stride = 1;
  Mesh mesh;  // of the drawn points
};

MapPoints MapPointsOf(const CheckResult& r) {
  constexpr size_t kMaxMapPoints = 150000;
  MapPoints m;
  for (size_t i = 0; i < r.field.surface_design.size(); ++i)
    if (std::isfinite(r.field.deviation_um[i])) m.all.push_back(i);
  m.stride = registration::ThinningStride(m.all.size(), kMaxMapPoints);
  PointSet pts;
  for (size_t j = 0; j < m.all.size(); j += m.stride) {
    m.drawn.push_back(m.all[j]);
    pts.points.push_back(r.field.surface_design[m.all[j]]);
  }
  m.mesh = metrology::Triangulate(pts);
  return m;
}

// A per-point field at the points `which`, NaN at the outliers.
std::vector<double> FieldAt(const CheckResult& r,
                            const std::vector<double>& all,
                            const std::vector<size_t>& which) {
  std::vector<double> v;
  v.reserve(which.size());
  for (size_t i : which) v.push_back(r.field.is_outlier[i] ? kNaN : all[i]);
  return v;
}

// A map of a subset says so, and counts what its scale leaves out of all the points.
void OfAllPoints(const MapPoints& m,
                 reports::MapPanel& map,
                 const std::vector<double>& values_all) {
  if (m.stride == 1) return;
  map.clipping = reports::ClippingOf(values_all, map.range);
  map.subset_note = Str("drawn from one point in ", m.stride, " (", m.drawn.size(), " of ",
                        m.all.size(), "); the counts are of all");
}

// The report page's pixels (report.png and report.pdf show the same drawing).
reports::Image RenderReport(const CheckResult& r) {
  const MapPoints map_points = MapPointsOf(r);
  const Mesh& mesh = map_points.mesh;
  const std::vector<size_t>& index = map_points.all;
  auto field = [&](const std::vector<double>& all) { return FieldAt(r, all, map_points.drawn); };
  const std::vector<double> dev = field(r.field.deviation_um);
  const std::vector<double> dev_all = FieldAt(r, r.field.deviation_um, index);
  const std::vector<double>& ds = r.power.mean_sphere_deviation_dpt;
  const std::vector<double>& dc = r.power.cylinder_deviation_dpt;
  const Tolerances& tol = r.options.tolerances;
  const double pv_half = std::isfinite(tol.pv_um) ? 0.5 * tol.pv_um : kNaN;
  reports::ValueRange dev_range = reports::CommonRange({&dev_all}, 0.0, true, 1.0);
  // The scale reaches past the PV tolerance's half band (1.2 times, as the power-deviation maps
  // do), so a lens well within tolerance looks pale at a glance and the band marks on the colour
  // bar and the histogram are always inside the scale, never hidden at its ends.
  if (std::isfinite(pv_half))
    dev_range.max = std::max(dev_range.max, 1.2 * pv_half), dev_range.min = -dev_range.max;
  std::vector<double> dev_marks;
  if (std::isfinite(pv_half)) dev_marks = {-pv_half, pv_half};

  reports::Page page;
  page.title = Str("lensqc check   ", r.lens_id, "   ", ToString(r.verdict));
  for (char& c : page.title) c = c == '\n' ? ' ' : c;
  page.header_color = reports::VerdictRgb(r.verdict);
  // The reason in the batch index's words, not the snake_case keys of result.json (issue 33.5).
  const std::vector<std::string> reason = ReasonInWords(r);
  page.header_lines = {Str(UtcNowIso(), "   lensqc ", LENSQC_VERSION, "   ",
                           reason.empty() ? std::string() : reason.front())};
  page.header_lines.insert(page.header_lines.end(), reason.begin() + (reason.empty() ? 0 : 1),
                           reason.end());
  page.header_lines.push_back(
      Str("design ", r.options.design_path.filename().string(), " (face ", r.face_index,
          ", sha256 ", Short(r.design_sha256), ")   measured ",
          r.options.measured_path.filename().string(), " (sha256 ", Short(r.measurement_sha256),
          ")"));
  page.columns = 3;

  reports::MapPanel dmap{"deviation from design (\u00b5m)", "\u00b5m", &mesh, dev, dev_range,
                         reports::Palette::kDiverging, 0.0, dev_marks, {}};
  OfAllPoints(map_points, dmap, dev_all);
  page.panels.push_back(dmap);
  std::vector<double> hist_values;
  for (size_t i = 0; i < r.field.deviation_um.size(); ++i)
    if (std::isfinite(r.field.deviation_um[i]) && !r.field.is_outlier[i] && r.field.in_aperture[i])
      hist_values.push_back(r.field.deviation_um[i]);
  page.panels.push_back(reports::HistogramPanel{"histogram of deviations", "\u00b5m", hist_values,
                                                dev_range, 40, reports::Palette::kDiverging,
                                                dev_marks});
  page.panels.push_back(StatisticsPanel(r));

  const std::vector<double> design_s = field(r.power.design_mean_sphere_dpt);
  const std::vector<double> measured_s = field(r.power.measured_mean_sphere_dpt);
  const std::vector<double> design_s_all = FieldAt(r, r.power.design_mean_sphere_dpt, index);
  const std::vector<double> measured_s_all = FieldAt(r, r.power.measured_mean_sphere_dpt, index);
  const reports::ValueRange s_range =
      reports::CommonRange({&design_s_all, &measured_s_all}, 0.5, false, 0.25);
  // One iso step for both maps, from the span of their values on the scale and the measured
  // power's noise, taken as the spread of measured against design (the RMS of the mean-sphere
  // deviation, which the local-noise U underestimates where the power fit's noise is correlated
  // over its zone): a few lines on a progressive lens, none on a sphere.
  const double power_noise_dpt =
      std::isfinite(r.power.stats.mean_sphere.rms_dpt) ? r.power.stats.mean_sphere.rms_dpt : 0.0;
  double lowest = s_range.max, highest = s_range.min;
  for (const std::vector<double>* f : {&design_s_all, &measured_s_all})
    for (double v : *f)
      if (std::isfinite(v)) lowest = std::min(lowest, v), highest = std::max(highest, v);
  const double iso_step = reports::IsoLineStep(
      std::max(0.0, std::min(highest, s_range.max) - std::max(lowest, s_range.min)),
      power_noise_dpt, kPowerLeastCountDpt);
  const std::string iso_title = iso_step > 0 ? Str(", iso-lines every ", iso_step, " D") : "";
  // The design and measured mean-sphere maps: one scale, one iso step.
  auto sphere_map = [&](const std::string& what, const std::vector<double>& values,
                        const std::vector<double>& values_all, double noise) {
    reports::MapPanel map{what + " mean sphere (D" + iso_title + ")", "D", &mesh, values, s_range,
                          reports::Palette::kViridis, iso_step, {}, {}};
    map.noise = noise;
    OfAllPoints(map_points, map, values_all);
    page.panels.push_back(std::move(map));
  };
  sphere_map("design", design_s, design_s_all, 0.0);
  sphere_map("measured", measured_s, measured_s_all, power_noise_dpt);
  // A power-deviation map: symmetric scale reaching past the tolerance, its band marked.
  auto deviation_map = [&](const std::string& title, const std::vector<double>& all, double limit) {
    reports::MapPanel panel{title, "D", &mesh, field(all), {}, reports::Palette::kDiverging,
                            0.0,   {},  {}};
    const std::vector<double> values_all = FieldAt(r, all, index);
    panel.range = reports::CommonRange({&values_all}, 0.5, true, 0.1);
    if (std::isfinite(limit)) {
      panel.range.max = std::max(panel.range.max, 1.2 * limit);
      panel.range.min = -panel.range.max;
      panel.marks = {-limit, limit};
    }
    OfAllPoints(map_points, panel, values_all);
    return panel;
  };
  page.panels.push_back(
      deviation_map("mean sphere: measured - design (D)", ds, tol.mean_sphere_dpt));
  page.panels.push_back(deviation_map("cylinder: measured - design (D)", dc, tol.cylinder_dpt));
  page.panels.push_back(RegistrationPanel(r));
  page.panels.push_back(CriteriaPanel(r));
  // The lens-level stages: the form's Zernike terms, the reference points' table.
  if (r.form_language.zernike) page.panels.push_back(reports::ZernikePanel{reports::MakeZernikeChart(*r.form_language.zernike)});
  if (r.form_language.iso10110) {
    const Iso10110Figures& f = *r.form_language.iso10110;
    reports::TextPanel iso{"form, ISO 10110-5 (\u00b5m)", {}};
    iso.rows = {{"sagitta error A", Fixed(f.sagitta_error_um, 3)},
                {"irregularity B", Fixed(f.irregularity_pv_um, 3)},
                {"rot. sym. irregularity C", Fixed(f.rotational_irregularity_pv_um, 3)},
                {"RMSt / RMSi / RMSa", Fixed(f.rms_total_um, 3) + " / " +
                                           Fixed(f.rms_irregularity_um, 3) + " / " +
                                           Fixed(f.rms_asymmetric_um, 3)},
                {"aperture radius", Fixed(f.radius_mm, 2) + " mm"}};
    iso.rows.push_back({"notation", f.Notation()});  // the panel wraps it to its column
    page.panels.push_back(iso);
  }
  if (r.lens_placement) page.panels.push_back(reports::PlacementPanel{PanelDataOf(*r.lens_placement)});
  // Every map shows where the outliers are (left out, so the holes around them are explained)
  // and where the reference points and their zones are.
  std::vector<Vec2> outliers_mm;
  for (size_t i : index)
    if (r.field.is_outlier[i]) outliers_mm.emplace_back(r.field.surface_design[i].x(), r.field.surface_design[i].y());
  const std::vector<reports::MapMark> marks =
      r.reference_power ? ReferenceMapMarks(*r.reference_power) : std::vector<reports::MapMark>{};
  for (reports::Panel& panel : page.panels)
    if (auto* map = std::get_if<reports::MapPanel>(&panel)) {
      map->points = marks;
      map->flagged_mm = outliers_mm;
      map->flagged_label = "outlier";
      if (r.job && r.job->outline) map->outline_mm = r.job->outline->vertices_mm;
    }
  if (r.corridor) {
    const reports::Image plot = reports::RenderCorridorProfile(*r.corridor);
    page.panels.push_back(reports::ImagePanel{"corridor profile (meridian through FC)", plot.width,
                                              plot.height, plot.rgb, plot.text});
  }
  if (r.reference_power) {
    // Across the page at the body text's size, not scaled into one cell (issue 33.5).
    const reports::Image table = reports::RenderReferenceTable(
        ReferenceTableOf(*r.reference_power), page.columns * page.panel_px - 8);
    page.panels.push_back(reports::ImagePanel{"reference points (surface power model)",
                                              table.width, table.height, table.rgb, table.text,
                                              page.columns});
  }
  if (r.lens_power) AddLensPowerPanels(*r.lens_power, page);
  return reports::RenderPage(page);
}

}  // namespace

std::string CheckOptionsJson(const CheckOptions& options) {
  return OptionsJson(options).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::vector<std::string> ReasonInWords(const CheckResult& r) {
  if (r.verdict == Verdict::kError) return {r.reason};
  return ReasonLines(VerdictGates(r, r.plausibility), r.criteria);
}

std::vector<std::filesystem::path> CheckOutputPaths(const std::filesystem::path& dir) {
  return {dir / "report.png", dir / "report.pdf", dir / "deviations.csv", dir / "deviations.ply",
          dir / "result.json"};
}

const char* ToString(DeviationsFormat format) {
  switch (format) {
    case DeviationsFormat::kCsv: return "csv";
    case DeviationsFormat::kPly: return "ply";
    case DeviationsFormat::kBoth: return "both";
    case DeviationsFormat::kAuto: return "auto";
  }
  return "csv";
}

DeviationsFormat ParseDeviationsFormat(const std::string& text) {
  for (DeviationsFormat f : {DeviationsFormat::kCsv, DeviationsFormat::kPly,
                             DeviationsFormat::kBoth, DeviationsFormat::kAuto})
    if (text == ToString(f)) return f;
  throw InvalidInputError(Str("deviations format '", PrintableText(text),
                              "' is none of csv, ply, both, auto"));
}

const char* ToString(DepthRendering rendering) {
  return rendering == DepthRendering::kEgl ? "egl" : "software";
}

DepthRendering ParseDepthRendering(const std::string& text) {
  for (DepthRendering r : {DepthRendering::kSoftware, DepthRendering::kEgl})
    if (text == ToString(r)) return r;
  throw InvalidInputError(
      Str("depth rendering '", PrintableText(text), "' is none of software, egl"));
}

DeviationsFiles DeviationsFilesFor(DeviationsFormat format, size_t points) {
  const bool ply = format == DeviationsFormat::kPly ||
                   (format == DeviationsFormat::kAuto && points > kDeviationsPlyAbovePoints);
  return {format == DeviationsFormat::kBoth || !ply, ply || format == DeviationsFormat::kBoth};
}

CorrectionFile MakeCorrectionFile(const CheckResult& r,
                                  const std::filesystem::path& path,
                                  const CorrectionOptions& options) {
  CorrectionFile c;
  c.path = path;
  // A correction rests on the registration and on the deviation over the lens: a run that did
  // not reach a verdict, or whose verdict a gate withheld, has neither.
  if (r.verdict == Verdict::kError)
    c.note = "the lens could not be checked";
  else if (!r.coverage.sufficient)
    c.note = Str("the measurement covers ", Fixed(100.0 * r.coverage.fraction, 1), " % of the ",
                 Fixed(r.coverage.aperture_mm, 1), " mm clear aperture, less than the ",
                 Fixed(100.0 * r.coverage.min_fraction, 1), " % a verdict needs");
  else if (!r.plausibility.plausible)
    c.note = "the registration is not a plausible pose: " + r.plausibility.reason;
  else if (!r.registration.converged)
    c.note = "the final fit did not converge: " + r.registration.termination;
  else if (!r.form_language.zernike || !r.design_surface)
    c.note = "no Zernike fit of the deviation (" + r.form_language.note + ")";
  if (!c.note.empty()) return c;
  // The points the series was fitted to: on the design, in the statistics aperture, no outlier.
  MeasuredArea area;
  area.radius_mm = r.coverage.spacing_mm;
  for (size_t i = 0; i < r.field.surface_design.size(); ++i)
    if (std::isfinite(r.field.deviation_um[i]) && !r.field.is_outlier[i] && r.field.in_aperture[i])
      area.points_mm.emplace_back(r.field.surface_design[i].x(), r.field.surface_design[i].y());
  try {
    c.grid = MakeCorrectionGrid(*r.design_surface, *r.form_language.zernike, options, &area);
    if (c.grid.known_nodes == 0)
      c.note = "no grid node lies on the design within the measured area";
    else
      c.text = FormatSagGrid(c.grid.grid);
  } catch (const InvalidInputError& e) {
    c.note = e.what();
  }
  return c;
}

void WriteCheckOutputs(const CheckResult& r, const std::filesystem::path& dir) {
  WriteCheckOutputs(r, dir, nullptr);
}

namespace {

// Earlier files that this run does not rewrite, moved aside (so that they vanish from their
// folders at once) and deleted when the object goes; Restore() puts them back.
class MovedAside {
 public:
  // Moves `path` aside if it is a regular file (not a device, a link to a device, or missing).
  void Add(const std::filesystem::path& path) {
    namespace fs = std::filesystem;
    std::error_code ec;
    if (!fs::is_regular_file(fs::symlink_status(path, ec))) return;
    files_.emplace_back(TemporaryFile(path), path);
    fs::rename(path, files_.back().first.Path(), ec);
    if (ec) {
      files_.back().first.Release();  // still under its own name
      files_.pop_back();
      Restore();
      throw IoError(path.string() + ": cannot remove the earlier file: " + ec.message());
    }
  }
  void Restore() {
    for (auto& [aside, original] : files_) {
      std::error_code ec;
      std::filesystem::rename(aside.Path(), original, ec);
      if (!ec) aside.Release();
    }
  }

 private:
  std::vector<std::pair<TemporaryFile, std::filesystem::path>> files_;
};

}  // namespace

void WriteCheckOutputs(const CheckResult& r,
                       const std::filesystem::path& dir,
                       const CorrectionFile* correction) {
  namespace fs = std::filesystem;
  // Never over an input (a measurement named deviations.csv inside the folder): the command line
  // refuses that before the check; this guards every other caller.
  std::vector<fs::path> outputs = CheckOutputPaths(dir);
  if (correction) outputs.push_back(correction->path);
  try {
    RefuseOutputsOverInputs(outputs, {{r.options.design_path, "design"},
                                      {r.options.measured_path, "measurement"}});
  } catch (const InvalidInputError& e) {
    throw IoError(e.what());
  }
  EnsureDirectory(dir);
  RemoveStaleTemporaries(dir);
  // Every file is written to a registered temporary name first (a SIGINT or SIGTERM removes
  // them); only when all are complete are they renamed into place, so a failure leaves the
  // folder as it was. result.json is the last.
  const bool maps = r.verdict != Verdict::kError;
  // A device (/dev/null) is written in place after the renames, never renamed over.
  const bool correction_file = correction && correction->text;
  std::error_code ec;
  const bool correction_in_place =
      correction_file && fs::exists(correction->path, ec) && !fs::is_regular_file(correction->path, ec);
  std::vector<std::pair<TemporaryFile, fs::path>> files;
  // The per-point files this result has (--deviations-format); the other one is moved aside.
  const DeviationsFiles per_point =
      DeviationsFilesFor(r.options.deviations_format, r.centres_measurement.size());
  std::vector<const char*> written, not_written;
  for (const auto& [name, on] : {std::pair{"report.png", true}, std::pair{"report.pdf", true},
                                 std::pair{"deviations.csv", per_point.csv},
                                 std::pair{"deviations.ply", per_point.ply}})
    (maps && on ? written : not_written).push_back(name);
  for (const char* name : written) files.emplace_back(TemporaryFile(dir / name), dir / name);
  if (correction_file && !correction_in_place)
    files.emplace_back(TemporaryFile(correction->path), correction->path);
  files.emplace_back(TemporaryFile(dir / "result.json"), dir / "result.json");
  // Writes files[k]; a write error names the file the user will look for, not its temporary name.
  auto write = [&](size_t k, const std::function<void(const fs::path&)>& into) {
    const fs::path& tmp = files[k].first.Path();
    try {
      into(tmp);
    } catch (const IoError& e) {
      const std::string m = e.what(), t = tmp.string();
      throw IoError(m.rfind(t, 0) == 0 ? files[k].second.string() + m.substr(t.size()) : m);
    }
  };
  const size_t json = files.size() - 1;
  // The per-point files and result.json are written on a second thread while the page is drawn and
  // compressed on this one (the station's file-to-verdict time is the sum otherwise); the future
  // is waited for, and its error rethrown, before anything is renamed.
  std::future<void> tables = std::async(std::launch::async, [&] {
    for (size_t k = 2; k < written.size(); ++k)
      write(k, [&](const fs::path& p) {
        const Timer timer;
        (std::string_view(written[k]) == "deviations.csv" ? WriteDeviationsCsv
                                                          : WriteDeviationsPly)(r, p);
        std::error_code size_ec;
        LogDebug(written[k], ": ", fs::file_size(p, size_ec) / 1e6, " MB in ", timer.Seconds(), " s");
      });
    write(json, [&](const fs::path& p) {
      // Replace, not throw: paths and messages are the user's bytes, not always valid UTF-8.
      WriteFileAtomically(
          p, FullResultJson(r, correction).dump(2, ' ', false,
                                                nlohmann::json::error_handler_t::replace) +
                 "\n");
    });
  });
  try {
    if (maps) {
      // The page is drawn and compressed once: report.png to look at, and report.pdf, a one-page
      // PDF to file, around the same compressed pixels.
      const reports::Image page = RenderReport(r);
      const std::string png = reports::EncodePng(reports::RowsOf(page), files[0].second.string());
      write(0, [&](const fs::path& p) { WriteFileAtomically(p, png); });
      write(1, [&](const fs::path& p) {
        WriteFileAtomically(p, reports::EncodePdfOfPng(
                                   png,
                                   {Str("lensqc check ", r.lens_id, " ", ToString(r.verdict)),
                                    Str("lensqc ", LENSQC_VERSION)},
                                   p.string()));
      });
    }
    if (correction_file && !correction_in_place)
      write(json - 1, [&](const fs::path& p) { WriteFileAtomically(p, *correction->text); });
  } catch (...) {
    tables.wait();  // its files are this function's; it must not outlive them
    throw;
  }
  tables.get();
  // Tests stop here to deliver a signal while the temporaries exist.
  if (const char* pause = std::getenv("LENSQC_TEST_PAUSE_BEFORE_RENAME_MS"))
    std::this_thread::sleep_for(std::chrono::milliseconds(std::atol(pause)));
  // An earlier run's files that this result does not rewrite (the maps after an error, a
  // correction surface this run has none of) are moved aside before the new result.json
  // appears, so that it never stands beside an earlier report or correction; they are deleted
  // once the new files are in place.
  MovedAside earlier;
  for (const char* name : not_written) earlier.Add(dir / name);
  if (correction && !correction->text) earlier.Add(correction->path);
  for (size_t k = 0; k < files.size(); ++k) {
    fs::rename(files[k].first.Path(), files[k].second, ec);
    if (ec) {
      if (k == 0) earlier.Restore();  // nothing of the new result is in place yet
      throw IoError(files[k].second.string() + ": cannot write: " + ec.message());
    }
    files[k].first.Release();
  }
  if (correction_in_place) WriteFileAtomically(correction->path, *correction->text);
  SyncFolder(dir);
  if (correction_file && !correction_in_place) {
    const fs::path folder = correction->path.parent_path();
    SyncFolder(folder.empty() ? fs::path(".") : folder);
  }
}  // `earlier` deletes the moved-aside files

}  // namespace lensqc::qc
