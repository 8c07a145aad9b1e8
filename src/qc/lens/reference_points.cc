#include "qc/lens/reference_points.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <iterator>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"
#include "qc/lens/json_io.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kNames[] = {"DRP", "NRP", "PRP", "FC"};


// The design surface point whose design-frame xy is `xy`: Newton on S(u, v).xy = xy from the
// foot point of `seed`. Returns false if it does not converge inside the face.
bool DesignPointAbove(const ExactSurface& design,
                      const Vec2& xy,
                      const Vec3& seed,
                      SurfacePoint* out) {
  const FootPoint f = design.Project(seed);
  Vec2 uv = f.uv;
  for (int it = 0; it < 30; ++it) {
    const SurfacePoint s = design.Evaluate(uv);
    const Vec2 r = xy - s.position.head<2>();
    if (r.norm() < 1e-10) {
      *out = s;
      return design.Contains(uv);
    }
    Eigen::Matrix2d j;
    j << s.du.x(), s.dv.x(), s.du.y(), s.dv.y();
    const Vec2 step = j.fullPivLu().solve(r);
    if (!step.allFinite()) return false;
    uv += step;
  }
  return false;
}

// The deviation operator's fit: least squares
//   w = a + b u + c v + d u^2 + e u v + f v^2 + g u^3 + h u^2 v + i u v^2 + j v^3
// of the normal deviations w over (u, v) in the tangent plane, in coordinates scaled by `radius`.
// The cubic terms follow a curvature error that changes linearly across the disc (a progressive's
// corridor) without biasing d, e, f, the curvature at the centre; on a disc they are orthogonal
// to the even terms, so they add no noise to them. `normal_inverse` receives the (d, e, f) block
// of (A^T A)^-1 in mm units.
struct DeviationFit {
  bool ok = false;
  double d = 0, e = 0, f = 0;  // second-order coefficients, 1/mm
  std::vector<double> residuals;
};
DeviationFit FitDeviationCubic(const std::vector<Vec3>& local, double radius,
                               Eigen::Matrix3d* normal_inverse) {
  using Row = Eigen::Matrix<double, 10, 1>;
  using Mat10 = Eigen::Matrix<double, 10, 10>;
  DeviationFit fit;
  Mat10 ata = Mat10::Zero();
  Row atb = Row::Zero();
  auto row = [&](const Vec3& p) {
    const double s = p.x() / radius, t = p.y() / radius;
    Row r;
    r << 1, s, t, s * s, s * t, t * t, s * s * s, s * s * t, s * t * t, t * t * t;
    return r;
  };
  for (const Vec3& p : local) {
    const Row r = row(p);
    ata.noalias() += r * r.transpose();
    atb.noalias() += r * p.z();
  }
  const Eigen::SelfAdjointEigenSolver<Mat10> eig(ata);
  const double lmin = eig.eigenvalues()(0), lmax = eig.eigenvalues()(9);
  // Points on a line or clustered in a corner of the circle span no cubic.
  if (!(lmin > 1e-9 * lmax)) return fit;
  const Mat10 inv = eig.eigenvectors() * eig.eigenvalues().cwiseInverse().asDiagonal() *
                    eig.eigenvectors().transpose();
  const Row scaled = inv * atb;
  const double r2 = radius * radius;
  fit.d = scaled(3) / r2;
  fit.e = scaled(4) / r2;
  fit.f = scaled(5) / r2;
  for (const Vec3& p : local) fit.residuals.push_back(p.z() - row(p).dot(scaled));
  if (normal_inverse) *normal_inverse = inv.block<3, 3>(3, 3) / (r2 * r2);
  fit.ok = std::isfinite(fit.d) && std::isfinite(fit.e) && std::isfinite(fit.f);
  return fit;
}

}  // namespace

std::vector<std::pair<std::string, Vec2>> ReferencePoints::Named() const {
  std::vector<std::pair<std::string, Vec2>> out;
  const std::optional<Vec2>* all[] = {&drp_mm, &nrp_mm, &prp_mm, &fc_mm};
  for (int i = 0; i < 4; ++i)
    if (*all[i]) out.emplace_back(kNames[i], **all[i]);
  return out;
}

ReferencePoints ParseReferencePoints(const std::string& text, const std::string& source) {
  std::string duplicate;
  std::set<std::string> seen;
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(
        text, [&](int depth, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
          if (event == nlohmann::json::parse_event_t::key && depth == 1 && duplicate.empty() &&
              !seen.insert(parsed.get<std::string>()).second)
            duplicate = parsed.get<std::string>();
          return true;
        });
  } catch (const nlohmann::json::exception& e) {
    throw InvalidInputError(source + ": not valid JSON: " + JsonErrorText(e.what()));
  }
  if (!j.is_object())
    throw InvalidInputError(source + ": must be one JSON object such as {\"DRP\": [0, 8]}");
  if (!duplicate.empty())
    throw InvalidInputError(source + ": key '" + Excerpt(duplicate) + "' appears twice");
  ReferencePoints points;
  std::optional<Vec2>* slots[] = {&points.drp_mm, &points.nrp_mm, &points.prp_mm, &points.fc_mm};
  for (const auto& [key, value] : j.items()) {
    const auto it = std::find(std::begin(kNames), std::end(kNames), key);
    if (it == std::end(kNames))
      throw InvalidInputError(source + ": unknown key '" + Excerpt(key) +
                              "' (expected DRP, NRP, PRP or FC)");
    if (!value.is_array() || value.size() != 2 || !value[0].is_number() || !value[1].is_number() ||
        !std::isfinite(value[0].get<double>()) || !std::isfinite(value[1].get<double>()))
      throw InvalidInputError(source + ": " + key + " must be [x, y], two finite numbers in mm");
    *slots[it - std::begin(kNames)] = Vec2(value[0].get<double>(), value[1].get<double>());
  }
  if (points.Empty())
    throw InvalidInputError(source + ": names no reference point (expected DRP, NRP, PRP or FC)");
  return points;
}

ReferencePoints ReadReferencePoints(const std::filesystem::path& path) {
  std::ifstream in = OpenForReading(path, input_kind::kReferencePoints);
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw IoError(path.string() + ": read failed");
  return ParseReferencePoints(text.str(), path.string());
}

void ReferencePowerOptions::Validate() const {
  if (!(point_radius_mm > 0 && std::isfinite(point_radius_mm)))
    throw InvalidInputError(
        Str("--reference-radius-mm must be a positive number, got ", point_radius_mm));
  if (!(zone_radius_mm > 0 && std::isfinite(zone_radius_mm)))
    throw InvalidInputError(
        Str("--zone-radius-mm must be a positive number, got ", zone_radius_mm));
  if (min_fit_points < 15)
    throw InvalidInputError(
        Str("reference point fits need at least 15 points, got ", min_fit_points));
  if (min_zone_sites < 1) throw InvalidInputError("zones need at least 1 site");
}

PointPower PowerAtPoint(const std::string& name,
                        const Vec2& xy_mm,
                        const PointPowerInput& input,
                        const ReferencePowerOptions& options) {
  if (!input.measured || !input.design_feet || !input.design)
    throw InvalidInputError(
        "reference point power: measured points, foot points and design needed");
  const std::vector<Vec3>& measured = *input.measured;
  const std::vector<Vec3>& feet = *input.design_feet;
  if (measured.size() != feet.size())
    throw InvalidInputError(Str("reference point power: ", measured.size(), " points but ",
                                feet.size(), " foot points"));
  ValidateRefractiveIndex(input.refractive_index);
  PointPower pp;
  pp.name = name;
  pp.xy_mm = xy_mm;
  const double r = options.point_radius_mm;
  std::vector<size_t> in_circle;
  size_t nearest = measured.size();
  double nearest_d2 = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < measured.size(); ++i) {
    const double d2 = (measured[i].head<2>() - xy_mm).squaredNorm();
    if (!measured[i].allFinite() || !feet[i].allFinite()) continue;
    if (d2 <= r * r) in_circle.push_back(i);
    if (d2 < nearest_d2) nearest_d2 = d2, nearest = i;
  }
  pp.count = in_circle.size();

  // The design point above the reference point, its analytic power and its tangent frame.
  pp.design.mean_sphere_dpt = pp.design.cylinder_dpt = pp.design.axis_deg = kNaN;
  SurfacePoint s0;
  const Vec3 seed = nearest < feet.size() ? Vec3(xy_mm.x(), xy_mm.y(), feet[nearest].z())
                                          : Vec3(xy_mm.x(), xy_mm.y(), 0.0);
  if (!DesignPointAbove(*input.design, xy_mm, seed, &s0)) {
    pp.note = "the design has no surface above this point";
    return pp;
  }
  pp.design = PowerFromCurvature(input.design->Curvature(s0.uv), input.refractive_index);
  pp.design_vector = ToPowerVector(pp.design);
  if (pp.count < options.min_fit_points) {
    pp.note = Str(pp.count, " measured points within ", r, " mm, needs at least ",
                  options.min_fit_points);
    return pp;
  }
  const Vec3 n = s0.normal.normalized();
  Vec3 e1 = Vec3::UnitX() - Vec3::UnitX().dot(n) * n;
  e1.normalize();
  const Vec3 e2 = n.cross(e1);
  // Each point's normal deviation (measured minus foot point, along the foot's normal, read
  // along the normal here: the same to a part in 10^3 over the disc) at its foot point's place in
  // the tangent plane.
  std::vector<Vec3> local;
  local.reserve(in_circle.size());
  for (size_t i : in_circle) {
    const Vec3 q = feet[i] - s0.position;
    local.emplace_back(q.dot(e1), q.dot(e2), (measured[i] - feet[i]).dot(n));
  }
  Eigen::Matrix3d inv;
  const DeviationFit fit = FitDeviationCubic(local, r, &inv);
  if (!fit.ok) {
    pp.note = "the points in the circle span no cubic (on a line or in one corner)";
    return pp;
  }
  // The power error is the deviation field's own curvature (to first order in the deviation):
  // M = -k (d + f), J0 = (P_xx - P_yy) / 2 = -k (d - f), J45 = -k e, k = 1000 (n - 1).
  const double k = (input.refractive_index - 1.0) * 1000.0;
  PowerVector delta;
  delta.m_dpt = -k * (fit.d + fit.f);
  delta.j0_dpt = -k * (fit.d - fit.f);
  delta.j45_dpt = -k * fit.e;
  double rss = 0;
  for (double v : fit.residuals) rss += v * v;
  const double sigma2 = rss / static_cast<double>(fit.residuals.size() - 10);
  pp.residual_rms_um = std::sqrt(rss / static_cast<double>(fit.residuals.size())) * 1e3;
  const double vdd = inv(0, 0), vff = inv(2, 2), vdf = inv(0, 2), vee = inv(1, 1);
  pp.u_mean_sphere_dpt = k * std::sqrt(sigma2 * std::max(0.0, vdd + vff + 2 * vdf));
  pp.u_j0_dpt = k * std::sqrt(sigma2 * std::max(0.0, vdd + vff - 2 * vdf));
  pp.u_j45_dpt = k * std::sqrt(sigma2 * vee);
  const double u_j = std::sqrt(0.5 * (pp.u_j0_dpt * pp.u_j0_dpt + pp.u_j45_dpt * pp.u_j45_dpt));
  pp.u_cylinder_error_dpt = 2 * u_j;
  pp.measured_vector = pp.design_vector + delta;
  pp.error = VectorDifference(pp.measured_vector, pp.design_vector);
  // The length of a noisy vector is biased upwards by its noise (a perfect lens would read a
  // cylinder error of about 2.5 u_J): the error's length less the noise's expected share,
  // sqrt(max(0, |dJ|^2 - u_J0^2 - u_J45^2)), is the unbiased estimate that is judged.
  const double j2 = delta.j0_dpt * delta.j0_dpt + delta.j45_dpt * delta.j45_dpt;
  pp.cylinder_error_raw_dpt = pp.error.cylinder_error_dpt;
  pp.error.cylinder_error_dpt =
      2.0 * std::sqrt(std::max(0.0, j2 - pp.u_j0_dpt * pp.u_j0_dpt - pp.u_j45_dpt * pp.u_j45_dpt));
  pp.measured = FromPowerVector(pp.measured_vector);
  pp.measured.gaussian_per_m2 = kNaN;
  pp.axis_error_deg = AxisDifferenceDeg(pp.measured.axis_deg, pp.design.axis_deg);
  // An axis turned by da moves J by C da at right angles to it.
  pp.u_axis_error_deg = pp.design.cylinder_dpt > 1e-9 ? u_j / pp.design.cylinder_dpt * 180.0 / M_PI
                                                      : std::numeric_limits<double>::infinity();
  pp.fitted = true;
  return pp;
}

ZoneErrors EvaluateZone(const std::string& name,
                        const Vec2& centre_mm,
                        double radius_mm,
                        const SiteErrors& sites) {
  const size_t n = sites.xy_mm.size();
  if (sites.mean_sphere_error_dpt.size() != n || sites.j0_error_dpt.size() != n ||
      sites.j45_error_dpt.size() != n)
    throw InvalidInputError("zone errors: site fields of different lengths");
  ZoneErrors z;
  z.name = name;
  z.centre_mm = centre_mm;
  z.radius_mm = radius_mm;
  double max_s = -1, max_c = -1;
  for (size_t i = 0; i < n; ++i) {
    if ((sites.xy_mm[i] - centre_mm).squaredNorm() > radius_mm * radius_mm) continue;
    const double ds = sites.mean_sphere_error_dpt[i];
    const double dc = sites.cylinder_error_dpt.size() == n
                          ? sites.cylinder_error_dpt[i]
                          : 2.0 * std::hypot(sites.j0_error_dpt[i], sites.j45_error_dpt[i]);
    if (!std::isfinite(ds) || !std::isfinite(dc)) continue;
    ++z.count;
    if (std::abs(ds) > max_s) max_s = std::abs(ds), z.max_mean_sphere_at_mm = sites.xy_mm[i];
    if (dc > max_c) max_c = dc, z.max_cylinder_at_mm = sites.xy_mm[i];
  }
  if (z.count) {
    z.max_abs_mean_sphere_error_dpt = max_s;
    z.max_cylinder_error_dpt = max_c;
  }
  return z;
}

namespace {

// The larger |principal power| of a sphero-cylinder: the meridian the sphere tables are read by.
double MeridianPower(const SurfacePower& p) {
  const double s = p.mean_sphere_dpt - 0.5 * p.cylinder_dpt;
  return std::max(std::abs(s), std::abs(s + p.cylinder_dpt));
}

Criterion JudgeOrNote(const std::string& name,
                      double value,
                      double limit,
                      double u,
                      size_t count,
                      size_t min_count,
                      const std::string& no_fit_note,
                      const std::string& standard) {
  if (!no_fit_note.empty()) return Unjudged(name, limit, no_fit_note);
  if (!std::isfinite(limit)) return Unjudged(name, limit, "no tolerance in " + standard);
  return Judge(name, value, limit, u, count, min_count);
}

}  // namespace

ReferencePowerResult EvaluateReferencePoints(const ReferencePoints& points,
                                             const PointPowerInput& input,
                                             const SiteErrors& sites,
                                             const ReferencePowerOptions& options) {
  options.Validate();
  ReferencePowerResult result;
  result.options = options;
  const StandardTables& tables = Tables(options.standard, options.lens_type);
  const bool progressive = options.lens_type == LensType::kProgressive;
  const PointPower* drp = nullptr;
  const PointPower* nrp = nullptr;
  for (const auto& [name, xy] : points.Named())
    result.points.push_back(PowerAtPoint(name, xy, input, options));
  for (const PointPower& p : result.points) {
    if (p.name == "DRP") drp = &p;
    if (p.name == "NRP") nrp = &p;
  }
  auto fit_note = [](const PointPower& p) { return p.fitted ? std::string() : p.note; };
  for (const PointPower& p : result.points) {
    if (p.name == "FC") continue;  // locates the others; no optical meaning of its own
    if (progressive && p.name != "DRP") continue;
    const double meridian = MeridianPower(p.design);
    const double c = p.design.cylinder_dpt;
    const std::string note = fit_note(p);
    result.criteria.push_back(
        JudgeOrNote(p.name + ".mean_sphere_error_dpt", std::abs(p.error.mean_sphere_error_dpt),
                    LookupTolerance(tables.sphere, meridian), 2 * p.u_mean_sphere_dpt, p.count,
                    options.min_fit_points, note, tables.name));
    result.criteria.push_back(
        JudgeOrNote(p.name + ".cylinder_error_dpt", p.error.cylinder_error_dpt,
                    CylinderTolerance(tables, meridian, c), 2 * p.u_cylinder_error_dpt, p.count,
                    options.min_fit_points, note, tables.name));
    const double axis_tol = LookupTolerance(tables.axis_deg, c);
    if (std::isfinite(axis_tol))  // below the table's first bound no axis tolerance applies
      result.criteria.push_back(JudgeOrNote(p.name + ".axis_error_deg", std::abs(p.axis_error_deg),
                                            axis_tol, 2 * p.u_axis_error_deg, p.count,
                                            options.min_fit_points, note, tables.name));
  }
  double addition_tol = kNaN;
  if (drp && nrp) {
    result.design_addition_dpt = nrp->design.mean_sphere_dpt - drp->design.mean_sphere_dpt;
    addition_tol = LookupTolerance(tables.addition, result.design_addition_dpt);
    if (drp->fitted && nrp->fitted) {
      result.addition_error_dpt =
          nrp->error.mean_sphere_error_dpt - drp->error.mean_sphere_error_dpt;
      result.u_addition_error_dpt = std::hypot(nrp->u_mean_sphere_dpt, drp->u_mean_sphere_dpt);
    }
    if (progressive) {
      const std::string note = !drp->fitted   ? "DRP: " + drp->note
                               : !nrp->fitted ? "NRP: " + nrp->note
                                              : std::string();
      result.criteria.push_back(
          JudgeOrNote("addition_error_dpt", std::abs(result.addition_error_dpt), addition_tol,
                      2 * result.u_addition_error_dpt, std::min(drp->count, nrp->count),
                      options.min_fit_points, note, tables.name));
    }
  }
  if (progressive && !(drp && nrp))
    result.notes.push_back(Str("the addition is not judged: a progressive lens needs both DRP "
                               "and NRP in the reference points (given: ",
                               drp ? "DRP" : nrp ? "NRP" : "neither", ")"));
  if (!sites.xy_mm.empty()) {
    for (const PointPower* p : {drp, nrp}) {
      if (!p || (p == nrp && !progressive)) continue;
      ZoneErrors z = EvaluateZone(p->name, p->xy_mm, options.zone_radius_mm, sites);
      const double meridian = MeridianPower(p->design);
      const double s_tol = p == nrp ? addition_tol : LookupTolerance(tables.sphere, meridian);
      const double c_tol = CylinderTolerance(tables, meridian, p->design.cylinder_dpt);
      const double u_s = std::isnan(sites.mean_sphere_uncertainty_dpt)
                             ? 2 * p->u_mean_sphere_dpt
                             : sites.mean_sphere_uncertainty_dpt;
      const double u_c = std::isnan(sites.cylinder_uncertainty_dpt)
                             ? 2 * p->u_cylinder_error_dpt
                             : sites.cylinder_uncertainty_dpt;
      // A zone about a point the design has no surface at (or no fit) is that point's note, not
      // a missing tolerance.
      const std::string zone_note = fit_note(*p);
      result.criteria.push_back(JudgeOrNote(p->name + ".zone_mean_sphere_error_dpt",
                                            z.max_abs_mean_sphere_error_dpt, s_tol, u_s, z.count,
                                            options.min_zone_sites, zone_note, tables.name));
      result.criteria.push_back(JudgeOrNote(p->name + ".zone_cylinder_error_dpt",
                                            z.max_cylinder_error_dpt, c_tol, u_c, z.count,
                                            options.min_zone_sites, zone_note, tables.name));
      result.zones.push_back(std::move(z));
    }
  }
  return result;
}

nlohmann::json ReferencePointsJson(const ReferencePowerResult& result) {
  nlohmann::json j = nlohmann::json::object();
  for (const PointPower& p : result.points) {
    j[p.name] = {
        {"x_mm", p.xy_mm.x()},
        {"y_mm", p.xy_mm.y()},
        {"count", p.count},
        {"fitted", p.fitted},
        {"note", p.note},
        {"design_mean_sphere_dpt", Num(p.design.mean_sphere_dpt)},
        {"measured_mean_sphere_dpt", Num(p.fitted ? p.measured.mean_sphere_dpt : kNaN)},
        {"mean_sphere_error_dpt", Num(p.fitted ? p.error.mean_sphere_error_dpt : kNaN)},
        {"design_cylinder_dpt", Num(p.design.cylinder_dpt)},
        {"measured_cylinder_dpt", Num(p.fitted ? p.measured.cylinder_dpt : kNaN)},
        {"cylinder_error_dpt", Num(p.fitted ? p.error.cylinder_error_dpt : kNaN)},
        {"cylinder_error_raw_dpt", Num(p.fitted ? p.cylinder_error_raw_dpt : kNaN)},
        {"design_axis_deg", Num(p.design.axis_deg)},
        {"axis_deg", Num(p.fitted ? p.measured.axis_deg : kNaN)},
        {"axis_error_deg", Num(p.fitted ? p.axis_error_deg : kNaN)},
        {"j0_error_dpt", Num(p.fitted ? p.error.delta.j0_dpt : kNaN)},
        {"j45_error_dpt", Num(p.fitted ? p.error.delta.j45_dpt : kNaN)},
        {"u_mean_sphere_dpt", Num(p.u_mean_sphere_dpt)},
        {"u_cylinder_error_dpt", Num(p.u_cylinder_error_dpt)},
        {"u_axis_error_deg", Num(p.u_axis_error_deg)},
        {"residual_rms_um", Num(p.residual_rms_um)},
    };
  }
  j["addition_error_dpt"] = Num(result.addition_error_dpt);
  j["u_addition_error_dpt"] = Num(result.u_addition_error_dpt);
  j["design_addition_dpt"] = Num(result.design_addition_dpt);
  nlohmann::json zones = nlohmann::json::object();
  for (const ZoneErrors& z : result.zones)
    zones[z.name] = {
        {"x_mm", z.centre_mm.x()},
        {"y_mm", z.centre_mm.y()},
        {"radius_mm", z.radius_mm},
        {"count", z.count},
        {"max_abs_mean_sphere_error_dpt", Num(z.max_abs_mean_sphere_error_dpt)},
        {"max_mean_sphere_at_mm", {z.max_mean_sphere_at_mm.x(), z.max_mean_sphere_at_mm.y()}},
        {"max_cylinder_error_dpt", Num(z.max_cylinder_error_dpt)},
        {"max_cylinder_at_mm", {z.max_cylinder_at_mm.x(), z.max_cylinder_at_mm.y()}}};
  j["zones"] = zones;
  j["standard"] = ToString(result.options.standard);
  j["lens_type"] = ToString(result.options.lens_type);
  j["point_radius_mm"] = result.options.point_radius_mm;
  j["frame"] = result.frame;
  j["notes"] = result.notes;
  j["operator"] = Str("cubic least-squares fit of the normal deviations from the exact design, "
                      "in the design's tangent plane, over a disc of radius ",
                      result.options.point_radius_mm,
                      " mm about each point; zones: the same on a 1 mm grid");
  j["zone_radius_mm"] = result.options.zone_radius_mm;
  return j;
}

namespace {

reports::JudgedFigure Judged(const ReferencePowerResult& r, const std::string& name, double value) {
  reports::JudgedFigure f;
  f.value = value;
  for (const Criterion& c : r.criteria)
    if (c.name == name) {
      f.limit = c.limit;
      f.uncertainty = c.uncertainty;
      f.verdict = c.verdict;
    }
  return f;
}

}  // namespace

reports::ReferenceTable ReferenceTableOf(const ReferencePowerResult& result) {
  reports::ReferenceTable t;
  t.title = "Power at the reference points";
  for (const PointPower& p : result.points) {
    reports::ReferenceTableRow row;
    row.name = p.name;
    row.xy_mm = p.xy_mm;
    row.count = p.count;
    row.design_mean_sphere_dpt = p.design.mean_sphere_dpt;
    row.design_cylinder_dpt = p.design.cylinder_dpt;
    if (p.fitted) {
      row.measured_mean_sphere_dpt = p.measured.mean_sphere_dpt;
      row.measured_cylinder_dpt = p.measured.cylinder_dpt;
      row.axis_deg = p.measured.axis_deg;
      // No axis where the measured cylinder has no axis tolerance (below the table's lower
      // bound) or is within its own noise (the expanded uncertainty the cylinder is judged by).
      row.no_axis = !std::isfinite(LookupTolerance(
                        Tables(result.options.standard, result.options.lens_type).axis_deg,
                        p.measured.cylinder_dpt)) ||
                    !(p.measured.cylinder_dpt > 2 * p.u_cylinder_error_dpt);
    }
    const double f = p.fitted ? 1.0 : kNaN;
    row.mean_sphere_error_dpt =
        Judged(result, p.name + ".mean_sphere_error_dpt", f * p.error.mean_sphere_error_dpt);
    row.cylinder_error_dpt =
        Judged(result, p.name + ".cylinder_error_dpt", f * p.error.cylinder_error_dpt);
    // An axis error means something only where the standard gives the design cylinder an axis
    // tolerance; elsewhere the table shows none (result.json keeps the figure).
    const bool has_axis = std::isfinite(LookupTolerance(
        Tables(result.options.standard, result.options.lens_type).axis_deg, p.design.cylinder_dpt));
    row.axis_error_deg =
        Judged(result, p.name + ".axis_error_deg", has_axis ? f * p.axis_error_deg : kNaN);
    t.rows.push_back(row);
  }
  if (std::isfinite(result.design_addition_dpt))
    t.extra.emplace_back("Addition error (NRP - DRP)",
                         Judged(result, "addition_error_dpt", result.addition_error_dpt));
  for (const ZoneErrors& z : result.zones) {
    t.extra.emplace_back(
        z.name + " zone max |dS|",
        Judged(result, z.name + ".zone_mean_sphere_error_dpt", z.max_abs_mean_sphere_error_dpt));
    t.extra.emplace_back(
        z.name + " zone max |dC| (vector)",
        Judged(result, z.name + ".zone_cylinder_error_dpt", z.max_cylinder_error_dpt));
  }
  const ReferencePowerOptions& o = result.options;
  t.notes.push_back(Str("Standard ", ToString(o.standard), " (", ToString(o.lens_type),
                        "); figures D and deg, error / tolerance, tolerances by the design's "
                        "surface power at the point."));
  t.notes.push_back(Str("One quadric fit over ", o.point_radius_mm,
                        " mm radius on the measured and on the design points; zones ",
                        o.zone_radius_mm, " mm. |dC|: the power-vector difference as a cylinder."));
  t.notes.push_back(
      "Model: the lens's power error at a point = this surface's power error there "
      "(other surface and thickness as designed), to first order.");
  return t;
}

std::vector<reports::MapMark> ReferenceMapMarks(const ReferencePowerResult& result) {
  std::vector<reports::MapMark> marks;
  for (const PointPower& p : result.points) {
    reports::MapMark m;
    m.name = p.name;
    m.xy_mm = p.xy_mm;
    if (p.name != "FC") m.point_radius_mm = result.options.point_radius_mm;
    for (const ZoneErrors& z : result.zones)
      if (z.name == p.name) m.zone_radius_mm = z.radius_mm;
    marks.push_back(m);
  }
  return marks;
}

reports::CorridorProfile CorridorProfileOf(const ReferencePowerResult& result,
                                           const PointPowerInput& input,
                                           double y_from_mm,
                                           double y_to_mm,
                                           double step_mm) {
  if (!(step_mm > 0 && std::isfinite(step_mm)))
    throw InvalidInputError(Str("corridor profile step must be positive, got ", step_mm));
  reports::CorridorProfile c;
  c.title = "Corridor profile";
  const PointPower* fc = nullptr;
  const PointPower* drp = nullptr;
  for (const PointPower& p : result.points) {
    if (p.name == "FC") fc = &p, c.fc_y_mm = p.xy_mm.y();
    if (p.name == "DRP") drp = &p, c.drp_y_mm = p.xy_mm.y();
    if (p.name == "NRP") c.nrp_y_mm = p.xy_mm.y();
  }
  if (!fc && !drp) throw InvalidInputError("corridor profile needs the FC or the DRP");
  c.x_mm = fc ? fc->xy_mm.x() : drp->xy_mm.x();
  c.design_addition_dpt = result.design_addition_dpt;
  c.measured_addition_dpt = result.design_addition_dpt + result.addition_error_dpt;
  const double lo = std::min(y_from_mm, y_to_mm), hi = std::max(y_from_mm, y_to_mm);
  for (double y = lo; y <= hi + 1e-9; y += step_mm) {
    const PointPower p = PowerAtPoint("corridor", Vec2(c.x_mm, y), input, result.options);
    reports::CorridorSample s;
    s.y_mm = y;
    s.design_mean_sphere_dpt = p.design.mean_sphere_dpt;
    s.design_cylinder_dpt = p.design.cylinder_dpt;
    if (p.fitted) {
      s.measured_mean_sphere_dpt = p.measured.mean_sphere_dpt;
      s.measured_cylinder_dpt = p.measured.cylinder_dpt;
    }
    if (std::isfinite(s.design_mean_sphere_dpt)) c.samples.push_back(s);
  }
  return c;
}

}  // namespace lensqc::qc
