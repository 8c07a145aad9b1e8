#include "qc/check/check_stages.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <unordered_map>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"
#include "core/power.h"
#include "core/statistics.h"
#include "core/text.h"
#include "metrology/jet_curvature.h"
#include "metrology/probe.h"
#include "registration/exact_refinement.h"
#include "registration/thinning.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

}  // namespace

// ---- 1. Inputs -------------------------------------------------------------------------------

double DesignApertureMm(const nurbs::Design& design) {
  if (design.face_index < 0 || design.face_index >= static_cast<int>(design.faces.size()))
    return 0.0;
  const Aabb& b = design.faces[static_cast<size_t>(design.face_index)].bounds;
  const double r = std::min({-b.min.x(), b.max.x(), -b.min.y(), b.max.y()});
  return r > 0 ? 2.0 * r : 0.0;
}

InputOptions InputOptionsFor(const CheckOptions& o) {
  return {.design_path = o.design_path,
          .measured_path = o.measured_path,
          .units = o.units,
          .min_points = static_cast<size_t>(o.jet_k) + 1,
          .aperture_mm = o.aperture_mm,
          .reference_points_path = o.reference_points_path,
          .fixture_path = o.fixture_path,
          .hold = o.hold,
          .prp_mm = o.prp_mm};
}

MeasuredPoints ReadMeasuredPoints(const InputOptions& options) {
  MeasuredPoints m;
  metrology::PointSetReadOptions pro;
  pro.unit = options.units;
  Sha256Stream hash;  // of the bytes the reader parsed, as it reads them
  pro.on_bytes = [&](std::string_view bytes) { hash.Update(bytes); };
  m.centres = metrology::ReadPointSet(options.measured_path, pro, &m.read_report);
  m.sha256 = hash.Hex();
  return m;
}

CheckInputs ReadCheckInputs(const InputOptions& options, const PreparedDesign& prepared) {
  return ReadCheckInputs(options, prepared, ReadMeasuredPoints(options));
}

CheckInputs ReadCheckInputs(const InputOptions& options, const PreparedDesign& prepared,
                            MeasuredPoints measured) {
  CheckInputs in;
  in.design = prepared.design;
  in.design_sha256 = prepared.sha256;
  in.centres = std::move(measured.centres);
  in.read_report = std::move(measured.read_report);
  in.measurement_sha256 = std::move(measured.sha256);
  const metrology::PointSetReport& report = in.read_report;
  in.warnings = report.warnings;
  if (!report.duplicate_indices.empty())
    in.warnings.push_back(Str(report.duplicate_indices.size(), " duplicate points (first at line ",
                              report.duplicate_lines.front(), ")"));
  if (!report.far_indices.empty())
    in.warnings.push_back(Str(report.far_indices.size(),
                              " points far from the rest (first at line ",
                              report.far_lines.front(), ")"));
  const std::string& path = options.measured_path.string();
  const size_t n = in.centres.size();
  if (n < options.min_points)
    throw InvalidInputError(Str(path, ": ", n, " points are too few for a check (at least ",
                                options.min_points, ")"));
  metrology::RequireAreaCoverage(options.measured_path, in.centres.points,
                                 report.duplicate_indices.size(), options.min_points);
  // A unit read wrongly scales the whole measurement by 1000: compare its extent with the
  // design's. A lens measured over less than a tenth of its design's width, or ten times wider
  // than it, is not the lens in these units.
  const nurbs::FaceInfo& face = in.design->faces.at(static_cast<size_t>(in.design->face_index));
  const double design_extent_mm =
      std::max(face.bounds.max.x() - face.bounds.min.x(), face.bounds.max.y() - face.bounds.min.y());
  const double ratio = report.extent_mm / design_extent_mm;
  if (design_extent_mm > 0 && (ratio >= 10.0 || ratio <= 0.1))
    throw InvalidInputError(Str(
        path, ": its extent of ", report.extent_mm, " mm (read in ", metrology::UnitName(options.units),
        ") is ", ratio >= 10 ? Str(ratio, " times") : Str("1/", 1.0 / ratio, " of"),
        " the design's ", design_extent_mm, " mm, which suggests a unit mix-up: check --units"));
  in.settings = metrology::ReadPointFileSettings(options.measured_path);
  in.source_name = options.measured_path.filename().string();
  if (options.aperture_mm > 0) {
    in.aperture_mm = options.aperture_mm;
    in.aperture_source = "the aperture option";
  } else if (in.settings.aperture_mm) {
    in.aperture_mm = *in.settings.aperture_mm;
    in.aperture_source = in.source_name + "'s aperture_mm comment";
  } else {
    in.aperture_mm = DesignApertureMm(*in.design);
    in.aperture_source = "the design's face";
    if (!(in.aperture_mm > 0))
      throw InvalidInputError(Str(options.design_path.string(),
                                  ": the design origin lies outside its face, so it has no clear "
                                  "aperture about it: give --aperture-mm"));
  }
  LogDebug("clear aperture ", in.aperture_mm, " mm, from ", in.aperture_source);
  if (!options.reference_points_path.empty())
    in.reference_points = ReadReferencePoints(options.reference_points_path);
  if (!options.fixture_path.empty()) in.design_from_machine = ReadFixtureFile(options.fixture_path);
  if (!options.hold.empty()) {
    if (!in.design_from_machine)
      throw InvalidInputError("--hold needs --fixture: the held components are the fixture's");
    in.hold = registration::ParseHeldDofs(options.hold, "--hold");
  }
  if (options.prp_mm.size() != 2)
    throw InvalidInputError(Str("--prp-mm takes two numbers X,Y (mm), got ", options.prp_mm.size()));
  // One PRP (issue 33.7): the reference-point file's, unless --prp-mm names another one, which is
  // an error rather than a silent choice.
  in.prp_mm = Vec2(options.prp_mm[0], options.prp_mm[1]);
  if (in.reference_points && in.reference_points->prp_mm) {
    const Vec2 file = *in.reference_points->prp_mm;
    if (!in.prp_mm.isZero() && (file - in.prp_mm).norm() > 1e-9)
      throw InvalidInputError(Str("--prp-mm ", in.prp_mm.x(), ",", in.prp_mm.y(),
                                  " disagrees with the PRP ", file.x(), ",", file.y(), " of ",
                                  options.reference_points_path.string(),
                                  ": give the PRP in one place"));
    in.prp_mm = file;
  }
  return in;
}

// ---- 2. Probe compensation -------------------------------------------------------------------

std::string DefaultLensId(const std::filesystem::path& measured_path) {
  // Names that say what the file is rather than which lens it is.
  static const char* const kGeneric[] = {
      "measured", "measurement", "measure", "points", "point", "pointcloud", "cloud", "scan",
      "data", "lens", "surface", "probe", "centres", "centers", "xyz", "back", "front",
      "result", "output", "out", "file", "export", "sample"};
  const std::string stem = measured_path.stem().string();
  const std::string lower = AsciiLower(stem);
  const bool generic =
      std::find(std::begin(kGeneric), std::end(kGeneric), lower) != std::end(kGeneric);
  if (!generic) return stem;
  const std::string folder = std::filesystem::absolute(measured_path).parent_path().filename().string();
  return folder.empty() ? stem : folder;
}

ResolvedOptions ResolvePointFileOptions(const CheckOptions& given,
                                        const metrology::PointFileSettings& settings,
                                        const std::string& file_name) {
  metrology::PointFileValues values = metrology::ResolvePointFileValues(
      given.probe_radius_mm, given.refractive_index, settings, file_name);
  ResolvedOptions r{given, std::move(values.probe_radius_source),
                    std::move(values.refractive_index_source)};
  r.options.probe_radius_mm = values.probe_radius_mm;
  r.options.refractive_index = values.refractive_index;
  LogInfo("probe radius ", r.options.probe_radius_mm, " mm (from ", r.probe_radius_source,
          "), refractive index ", r.options.refractive_index, " (from ", r.refractive_index_source, ")");
  return r;
}

PointSet CompensateWithJetNormals(const PointSet& centres,
                                  double probe_radius_mm,
                                  int jet_k,
                                  size_t max_points) {
  metrology::JetOptions jo;
  jo.k = jet_k;
  size_t stride = 1;
  PointSet thinned;
  thinned.points = registration::ThinByStride(centres.points, max_points, &stride);
  if (stride == 1) return metrology::CompensateProbeWithJetNormals(centres, probe_radius_mm, jo);
  thinned.source_path = centres.source_path;
  for (size_t i = 0; i < centres.size(); i += stride) {
    if (!centres.source_lines.empty()) thinned.source_lines.push_back(centres.source_lines[i]);
    if (!centres.normals.empty()) thinned.normals.push_back(centres.normals[i]);
  }
  LogDebug("probe compensation for the registration: one centre in ", stride, " of ",
           centres.size(), ", ", thinned.size(), " in all");
  return metrology::CompensateProbeWithJetNormals(thinned, probe_radius_mm, jo);
}

// ---- 3. Registration against a fixture ------------------------------------------------------

// True when most of the measured points (a subsample of at most 400), carried into the design
// frame by the fixture, lie over the design's face and within 2 mm of it.
bool FixtureOverlapsDesign(const ExactSurface& design, const std::vector<Vec3>& points,
                           const Rigid3d& design_from_machine) {
  if (points.empty()) return false;
  const size_t stride = std::max<size_t>(1, points.size() / 400);
  std::vector<Vec3> queries;
  for (size_t i = 0; i < points.size(); i += stride) queries.push_back(design_from_machine * points[i]);
  const std::vector<FootPoint> feet = design.ProjectAll(queries);
  size_t near = 0;
  for (const FootPoint& f : feet)
    if (f.converged && f.inside && std::abs(f.signed_distance_mm) < 2.0) ++near;
  return 2 * near > feet.size();
}

// Of the poses a half-turn-symmetric design cannot tell apart (D and Rz(pi) D), the one whose
// placement against the fixture turns least about z: the made lens's pose.
Rigid3d NearestToFixture(const Rigid3d& design_from_measurement, const Rigid3d& design_from_machine) {
  const Rigid3d half_turn = Rigid3d::FromAxisAngle(Vec3::UnitZ(), M_PI, Vec3::Zero());
  const Rigid3d flipped = half_turn * design_from_measurement;
  auto twist = [&](const Rigid3d& d) {
    return std::abs(TwistAboutZRad(design_from_machine * d.Inverse()));
  };
  return twist(flipped) < twist(design_from_measurement) ? flipped : design_from_measurement;
}

// ---- 4. Deviation rounds ---------------------------------------------------------------------

FittedDeviation FitDeviation(const ExactSurface& design, const std::vector<Vec3>& centres,
                             const Rigid3d& start, const metrology::DeviationOptions& options,
                             const registration::ExactRefinementOptions& fit_options,
                             const std::string& path,
                             metrology::OutlierNeighbourhoods centres_neighbourhoods) {
  registration::ExactRefinementOptions lsq = fit_options;
  lsq.robust_kernel = registration::RobustKernel::kNone;  // the ideal fit of the good points
  FittedDeviation out;
  const metrology::PoseFit fit = [&](const std::vector<Vec3>& used,
                                     const std::vector<Vec2>& seeds_uv, const Rigid3d& from) {
    out.fit = registration::RefineExact(design, used, from, lsq, &seeds_uv);
    return out.fit.design_from_measurement;
  };
  out.field = metrology::RunDeviationRounds(design, centres, start, options, fit, path,
                                           std::move(centres_neighbourhoods));
  return out;
}

// ---- 5. Coverage and plausibility ------------------------------------------------------------

double SymmetryRadiusMm(const CheckInputs& in) { return 0.4 * in.aperture_mm; }

PlacementOptions PlacementOptionsFor(const CheckOptions& o, const CheckInputs& in) {
  PlacementOptions p;
  p.prp_mm = in.prp_mm;
  p.symmetry_radius_mm = SymmetryRadiusMm(in);
  p.refractive_index = o.refractive_index;
  if (!(o.axis_deg == 0.0)) p.axis_limit_deg = o.axis_deg;  // NaN: off; 0: the ANSI table
  p.prism_limit_dpt = o.prism_dpt;
  p.decentration_limit_mm = o.decentration_mm;
  p.thickness_limit_mm = o.thickness_mm;
  return p;
}

Plausibility CheckPlausibility(const DeviationField& field, double aperture_mm,
                               bool check_origin) {
  Plausibility p;
  p.on_design_fraction = field.OnDesignFraction();
  p.origin_limit_mm = 0.25 * 0.5 * aperture_mm;
  Vec2 sum = Vec2::Zero();
  size_t count = 0;
  for (size_t i = 0; i < field.size(); ++i)
    if (std::isfinite(field.deviation_um[i])) sum += field.surface_design[i].head<2>(), ++count;
  p.origin_offset_mm = count ? (sum / static_cast<double>(count)).norm() : kNaN;
  std::vector<std::string> why;
  if (p.on_design_fraction < kMinOnDesignFraction)
    why.push_back(Str("the fit leaves ", Percent(1.0 - p.on_design_fraction),
                      " of the points off the design (at most ",
                      Percent(1.0 - kMinOnDesignFraction), " for a lens on a measuring machine)"));
  if (check_origin && !(p.origin_offset_mm <= p.origin_limit_mm))
    why.push_back(Str("the design origin lies ", std::round(p.origin_offset_mm * 100) / 100,
                      " mm from the centre of the measured points (more than a quarter of the ",
                      0.5 * aperture_mm, " mm aperture radius)"));
  p.plausible = why.empty();
  for (size_t i = 0; i < why.size(); ++i) p.reason += (i ? "; " : "") + why[i];
  return p;
}

LensPlacement MachinePlacement(const Rigid3d& design_from_measurement) {
  const Rigid3d m = design_from_measurement.Inverse();  // measurement_from_design
  LensPlacement p;
  p.decentration_mm = m.translation.head<2>();
  p.decentration_norm_mm = p.decentration_mm.norm();
  const Vec3 axis = m.rotation * Vec3::UnitZ();
  p.tilt_arcmin = std::acos(std::clamp(axis.z(), -1.0, 1.0)) * 180.0 / M_PI * 60.0;
  p.rotation_about_axis_deg = TwistAboutZRad(m) * 180.0 / M_PI;
  return p;
}

// ---- 6. Statistics and form ------------------------------------------------------------------

OutsideJudgedArea OutsideJudgedAreaOf(const DeviationField& field, double pv_limit_um,
                                      double aperture_mm, const std::string& aperture_source) {
  OutsideJudgedArea out;
  double lo = kNaN, hi = kNaN, outside_max = kNaN;
  for (size_t i = 0; i < field.size(); ++i) {
    const double d = field.deviation_um[i];
    if (!std::isfinite(d) || field.is_outlier[i]) continue;
    lo = std::isnan(lo) ? d : std::min(lo, d);
    hi = std::isnan(hi) ? d : std::max(hi, d);
    if (field.in_aperture[i]) continue;
    ++out.count;
    outside_max = std::isnan(outside_max) ? std::abs(d) : std::max(outside_max, std::abs(d));
  }
  out.max_abs_deviation_um = outside_max;
  out.pv_all_um = hi - lo;
  if (out.count > 0 && std::isfinite(pv_limit_um) && out.pv_all_um > pv_limit_um)
    out.warning = Str(out.count, " measured points lie outside the judged ",
                      aperture_mm > 0 ? Str(aperture_mm, " mm aperture") : "area",
                      " (from ", aperture_source, ") and reach ",
                      Fixed(outside_max, 2), " um; over every point the PV is ",
                      Fixed(out.pv_all_um, 2), " um, above the ", pv_limit_um,
                      " um PV limit: check that the aperture is the one the QC plan judges");
  return out;
}

FormLanguage ComputeFormLanguage(const std::vector<Vec3>& positions,
                                 const std::vector<double>& deviation_um, double radius_mm,
                                 int zernike_order) {
  FormLanguage f;
  std::vector<Vec2> xy;
  xy.reserve(positions.size());
  for (const Vec3& p : positions) xy.push_back(p.head<2>());
  try {
    ZernikeFitOptions zo;
    zo.order = zernike_order;
    zo.radius_mm = radius_mm;
    f.zernike = FitZernike(xy, deviation_um, zo);
    Iso10110Options io;
    io.radius_mm = f.zernike->radius_mm;
    f.iso10110 = ComputeIso10110Figures(xy, deviation_um, io);
  } catch (const InvalidInputError& e) {
    f.note = e.what();
  }
  return f;
}

// ---- 7. Surface power ------------------------------------------------------------------------

namespace {

// The zones' sites: the reference-point operator on a `step_mm` grid over the zone discs around
// DRP and NRP (the noise-debiased cylinder error of each, so that a zone's maximum is not the
// noise's).
SiteErrors ZoneSites(const ReferencePoints& points, const PointPowerInput& input,
                     const ReferencePowerOptions& options, double step_mm) {
  std::vector<Vec2> xy;
  const double r = options.zone_radius_mm;
  const int n = static_cast<int>(std::floor(r / step_mm));
  for (const std::optional<Vec2>& centre : {points.drp_mm, points.nrp_mm}) {
    if (!centre) continue;
    for (int i = -n; i <= n; ++i)
      for (int j = -n; j <= n; ++j) {
        const Vec2 d(i * step_mm, j * step_mm);
        if (d.squaredNorm() <= r * r) xy.push_back(*centre + d);
      }
  }
  // Only points within a fit's reach of a zone can enter its fits: the others are left out once
  // here rather than passed over by every fit (a scan has millions).
  const double reach = r + options.point_radius_mm;
  std::vector<Vec3> near_measured, near_feet;
  for (size_t i = 0; i < input.measured->size(); ++i) {
    const Vec2 p = (*input.measured)[i].head<2>();
    for (const std::optional<Vec2>& centre : {points.drp_mm, points.nrp_mm})
      if (centre && (p - *centre).squaredNorm() <= reach * reach) {
        near_measured.push_back((*input.measured)[i]);
        near_feet.push_back((*input.design_feet)[i]);
        break;
      }
  }
  const PointPowerInput near{&near_measured, &near_feet, input.design, input.refractive_index};
  std::vector<PointPower> fits(xy.size());
  ParallelFor(xy.size(), [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) fits[k] = PowerAtPoint("site", xy[k], near, options);
  });
  SiteErrors s;
  for (const PointPower& p : fits) {
    if (!p.fitted) continue;
    s.xy_mm.push_back(p.xy_mm);
    s.mean_sphere_error_dpt.push_back(p.error.mean_sphere_error_dpt);
    s.j0_error_dpt.push_back(p.error.delta.j0_dpt);
    s.j45_error_dpt.push_back(p.error.delta.j45_dpt);
    s.cylinder_error_dpt.push_back(p.error.cylinder_error_dpt);
  }
  return s;
}

}  // namespace

ReferencePowerResult ComputeReferencePower(const ReferencePoints& points,
                                           const ExactSurface& design, const DeviationField& field,
                                           double refractive_index,
                                           const ReferencePowerOptions& options,
                                           std::optional<reports::CorridorProfile>* corridor,
                                           double half_span_mm) {
  std::vector<Vec3> good, feet;
  for (size_t i = 0; i < field.size(); ++i)
    if (std::isfinite(field.deviation_um[i]) && !field.is_outlier[i]) {
      good.push_back(field.surface_design[i]);
      feet.push_back(field.feet[i].position);
    }
  const PointPowerInput input{&good, &feet, &design, refractive_index};
  const SiteErrors sites = ZoneSites(points, input, options, 1.0);
  ReferencePowerResult result = EvaluateReferencePoints(points, input, sites, options);
  if (corridor && options.lens_type == LensType::kProgressive && (points.fc_mm || points.drp_mm) &&
      half_span_mm > 0)
    *corridor = CorridorProfileOf(result, input, -half_span_mm, half_span_mm, 0.5);
  return result;
}

// ---- 8. Uncertainty --------------------------------------------------------------------------

// ---- 9. Verdict ------------------------------------------------------------------------------

std::vector<Criterion> JudgeTolerances(const Tolerances& tol, const DeviationStats& deviation,
                                       const PowerStats& power, const UncertaintyBudget& u) {
  std::vector<Criterion> out;
  const size_t points = deviation.count, sites = power.count;
  if (std::isfinite(tol.pv_um))
    out.push_back(Judge("pv_um", deviation.pv_um, tol.pv_um, u.pv_um, points, kMinFormPoints));
  if (std::isfinite(tol.rms_um))
    out.push_back(Judge("rms_um", deviation.rms_um, tol.rms_um, u.rms_um, points, kMinFormPoints));
  // A power P95 the noise alone could bring to its limit is not the lens's (issue 33.2).
  auto judge_power = [&](const char* name, double value, double noise_p95, double limit) {
    Criterion c = Judge(name, value, limit, u.power_dpt, sites, kMinPowerSites);
    const double guard = u.power_dpt;
    // The part of the P95 beyond the noise's, combined in quadrature (noise and error add as
    // independent vectors): an error that alone exceeds limit + U fails whatever the noise.
    const double beyond_noise = std::sqrt(std::max(0.0, value * value - noise_p95 * noise_p95));
    if (c.verdict == Verdict::kPass || !std::isfinite(noise_p95) || !(noise_p95 >= limit - guard) ||
        beyond_noise > limit + guard)
      return c;
    c.verdict = Verdict::kIndeterminate;
    c.note = Str("too noisy to judge power: the measurement's noise alone (", Fixed(u.noise_um, 2),
                 " um) gives a P95 of ", Fixed(noise_p95, 3), " D against the ", limit,
                 " D limit; remeasure, or a larger power radius");
    return c;
  };
  if (std::isfinite(tol.mean_sphere_dpt))
    out.push_back(judge_power("mean_sphere_dpt", power.mean_sphere.p95_abs_dpt,
                              u.noise_power.mean_sphere.p95_abs_dpt, tol.mean_sphere_dpt));
  if (std::isfinite(tol.cylinder_dpt))
    out.push_back(judge_power("cylinder_dpt", power.cylinder.p95_abs_dpt,
                              u.noise_power.cylinder.p95_abs_dpt, tol.cylinder_dpt));
  return out;
}

std::vector<std::string> VerdictGates(const CheckResult& r, const Plausibility& plausibility) {
  std::vector<std::string> gates;
  if (r.criteria.empty()) gates.push_back("no criterion enabled");
  if (!r.coverage.sufficient)
    gates.push_back(
        r.job && r.job->outline
            ? Str("the measured points cover ", Percent(r.coverage.fraction),
                  " of the edged lens (", r.coverage.aperture_source, "; a verdict needs ",
                  Percent(r.coverage.min_fraction), "): measure the whole edged lens")
            : Str("the measured points cover ", Percent(r.coverage.fraction), " of the ",
                  r.coverage.aperture_mm, " mm clear aperture (from ", r.coverage.aperture_source,
                  "; a verdict needs ", Percent(r.coverage.min_fraction),
                  "): measure the whole aperture, or give the QC plan's clear aperture "
                  "with --aperture-mm (or the point file's aperture_mm comment)"));
  if (!plausibility.plausible) gates.push_back("implausible registration: " + plausibility.reason);
  if (!r.registration.converged)
    gates.push_back("registration did not converge: " + r.registration.termination);
  return gates;
}

void DecideVerdict(const std::vector<std::string>& gates, CheckResult& r) {
  r.verdict = CombineCriteria(r.criteria);
  std::vector<std::string> why = gates;
  if (!gates.empty()) r.verdict = Verdict::kIndeterminate;
  for (const Criterion& c : r.criteria)
    if (c.verdict != Verdict::kPass) why.push_back(Describe(c));
  r.reason.clear();
  for (size_t i = 0; i < why.size(); ++i) r.reason += (i ? "; " : "") + why[i];
  if (r.reason.empty()) r.reason = "all criteria met outside their guard bands";
}

}  // namespace lensqc::qc
