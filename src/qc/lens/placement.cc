#include "qc/lens/placement.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <iomanip>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "core/errors.h"
#include "core/log.h"
#include "core/statistics.h"
#include "core/text.h"
#include "metrology/deviation_field.h"
#include "qc/lens/design_symmetry.h"
#include "qc/lens/json_io.h"
#include "registration/thinning.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kDeg = 180.0 / M_PI;
constexpr const char* kFixtureField = "design_from_machine";

// nlohmann keeps the last of two equal keys without a word; a fixture with two matrices is
// ambiguous, so the file is parsed once more with a callback that sees every key.
void RejectDuplicateKeys(const std::filesystem::path& path) {
  std::ifstream in = OpenForReading(path, input_kind::kFixture);
  std::vector<std::set<std::string>> open_objects;
  std::string duplicate;
  const nlohmann::json::parser_callback_t callback = [&](int, nlohmann::json::parse_event_t event,
                                                         nlohmann::json& parsed) {
    using Event = nlohmann::json::parse_event_t;
    if (event == Event::object_start) open_objects.emplace_back();
    if (event == Event::object_end && !open_objects.empty()) open_objects.pop_back();
    if (event == Event::key && !open_objects.empty() && duplicate.empty() &&
        !open_objects.back().insert(parsed.get<std::string>()).second)
      duplicate = parsed.get<std::string>();
    return true;
  };
  try {
    const nlohmann::json again = nlohmann::json::parse(in, callback);
    if (again.is_discarded()) throw InvalidInputError(path.string() + ": not valid JSON");
  } catch (const nlohmann::json::exception& e) {
    throw InvalidInputError(path.string() + ": not valid JSON: " + JsonErrorText(e.what()));
  }
  if (!duplicate.empty())
    throw InvalidInputError(Str(path.string(), ": field '", Excerpt(duplicate), "' appears twice"));
}

std::string Signed(double v, int decimals) { return (v >= 0 ? "+" : "") + Fixed(v, decimals); }


Eigen::Quaterniond RotationFromVector(const Vec3& r) {
  const double angle = r.norm();
  return angle > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, r / angle))
                   : Eigen::Quaterniond::Identity();
}

double WrapPi(double a) {
  while (a > M_PI) a -= 2 * M_PI;
  while (a <= -M_PI) a += 2 * M_PI;
  return a;
}

// The point of `motion * design` above (x, y): Newton on the x, y of the moved surface point.
struct PointAboveResult {
  SurfacePoint point;  // of the design, in the design frame (not moved)
  bool found = false;
};
PointAboveResult PointAbove(const ExactSurface& design, const Rigid3d& motion, const Vec2& xy,
                            const Vec2& seed_uv) {
  const Mat3 r = motion.RotationMatrix();
  Vec2 uv = seed_uv;
  PointAboveResult out;
  for (int it = 0; it < 60; ++it) {
    const SurfacePoint s = design.Evaluate(uv);
    const Vec2 f = (motion * s.position).head<2>() - xy;
    if (f.norm() < 1e-11) {
      out.point = s;
      out.found = true;
      return out;
    }
    Eigen::Matrix2d j;
    j.col(0) = (r * s.du).head<2>();
    j.col(1) = (r * s.dv).head<2>();
    const Vec2 step = j.fullPivLu().solve(-f);
    if (!step.allFinite()) break;
    uv += step;
  }
  return out;
}

// The placement figures as a function of E, for the Jacobian: twist (rad), decentration x, y
// (mm), thickness error (mm), and the prism vector b / cos(theta) (3, of length tan(theta)), b the
// component of the design normal's change towards the thicker side (minus the made normal's
// tangential part).
using Quantities = Eigen::Matrix<double, 7, 1>;

struct PrpFrame {
  Vec2 xy = Vec2::Zero();
  Vec2 uv = Vec2::Zero();   // design parameter at the PRP
  double z_mm = 0.0;        // design height there
  Vec3 normal = Vec3::UnitZ();
  bool half_turn = false;   // the design is its own image under a half turn about z
};

Quantities QuantitiesOf(const ExactSurface& design, const PrpFrame& prp, const Rigid3d& e) {
  const PointAboveResult made = PointAbove(design, e, prp.xy, prp.uv);
  if (!made.found || !design.Contains(made.point.uv))
    // With a fixture far from the measured lens the made surface (the fit carried into the
    // fixture's frame) lies beside the design; the fixture is then what is wrong, not the PRP.
    throw InvalidInputError(
        e.translation.head<2>().norm() > 5.0 || RotationAngleRad(e) > 0.5
            ? Str("--fixture: the fixture places the design ", Fixed(e.translation.norm(), 1),
                  " mm and ", Fixed(RotationAngleRad(e) * kDeg, 1),
                  " deg from the measured lens, which then has no point above the PRP (",
                  prp.xy.x(), ", ", prp.xy.y(), "): is it this machine's fixture?")
            : Str("--prp-mm ", prp.xy.x(), ",", prp.xy.y(),
                  ": the made surface has no point above the PRP"));
  const Vec3 n_made = e.rotation * made.point.normal;
  const double cos_theta = n_made.dot(prp.normal);
  const Vec3 b = -(n_made - cos_theta * prp.normal);
  Quantities q;
  q[0] = TwistAboutZRad(e);
  // A half-turn-symmetric design's twist is a cylinder axis's: within (-90, 90] degrees.
  if (prp.half_turn) q[0] = 0.5 * WrapPi(2.0 * q[0]);
  q[1] = e.translation.x();
  q[2] = e.translation.y();
  q[3] = (e * made.point.position).z() - prp.z_mm;
  q.tail<3>() = b / cos_theta;
  return q;
}

// E after the fit's left increment (omega, t) of design_from_measurement: E' = E * P^-1.
Rigid3d Perturbed(const Rigid3d& e, const Vec6& delta) {
  return e * Rigid3d(RotationFromVector(delta.head<3>()), delta.tail<3>()).Inverse();
}

Quantities Derivative(const ExactSurface& design, const PrpFrame& prp, const Rigid3d& e,
                      const Vec6& direction) {
  const double h = 1e-5;
  Quantities d = (QuantitiesOf(design, prp, Perturbed(e, h * direction)) -
                  QuantitiesOf(design, prp, Perturbed(e, -h * direction))) /
                 (2 * h);
  d[0] = (prp.half_turn ? 0.5 * WrapPi(d[0] * 4 * h) : WrapPi(d[0] * 2 * h)) / (2 * h);
  return d;
}

// Standard uncertainty of |v| for a vector with covariance c; at |v| = 0 the largest direction.
double MagnitudeU(const Eigen::VectorXd& v, const Eigen::MatrixXd& c) {
  if (v.norm() > 1e-12) {
    const Eigen::VectorXd g = v.normalized();
    return std::sqrt(std::max(0.0, g.dot(c * g)));
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(c);
  return std::sqrt(std::max(0.0, eig.eigenvalues().maxCoeff()));
}

nlohmann::json FigureJson(const PlacementFigure& f) { return Num(f.value); }

void PutFigure(nlohmann::json& j, const std::string& name, const PlacementFigure& f) {
  j[name] = Num(f.value);
  j[name + "_u"] = f.determined ? Num(f.u) : nlohmann::json();
  j[name + "_determined"] = f.determined;
  j[name + "_applicable"] = f.applicable;
}

// Which figures the data determine, and which apply to the design at all (qc/lens/design_symmetry.h),
// from the fit's undetermined directions; and the decentration's slides along the design's
// symmetries (rank 0: none, 1: one direction, `across` is perpendicular to it; 2: the plane).
struct Determination {
  std::array<bool, 7> determined{}, applicable{};
  int slide_rank = 0;
  Vec2 across = Vec2::UnitY();
};
Determination Classify(const ExactSurface& design, const PrpFrame& prp, const Rigid3d& e,
                       const PlacementFit& fit, double symmetry_radius_mm) {
  // A figure is undetermined when it changes along a direction the data cannot determine (per
  // unit of the direction's scaled form: lengths in mm per mm, angles times L); not applicable
  // when that direction is a symmetry of the design (then no measurement could determine it).
  Determination out;
  std::array<bool, 7>& determined = out.determined;
  std::array<bool, 7>& applicable = out.applicable;
  determined.fill(true);
  applicable.fill(true);
  std::vector<Vec2> symmetric_slides;  // decentration changes along the design's symmetries
  SymmetryTestOptions symmetry;
  symmetry.radius_mm = symmetry_radius_mm;
  const double length = fit.characteristic_length_mm;
  for (const registration::UndeterminedDirection& d : fit.undetermined) {
    Vec6 delta;
    delta << d.direction_scaled.head<3>() / length, d.direction_scaled.tail<3>();
    const Quantities dq = Derivative(design, prp, e, delta);
    std::array<bool, 7> changes;
    bool any = dq.segment<2>(1).norm() > 1e-3;  // a slide of the decentration
    for (int i = 0; i < 7; ++i) {
      changes[i] = std::abs(dq[i]) * ((i == 0 || i >= 4) ? length : 1.0) > 1e-3;
      any |= changes[i];
    }
    if (!any) continue;  // no figure moves along it: whether it is a symmetry does not matter
    const bool symmetric =
        IsSymmetryDirection(design, delta.head<3>(), delta.tail<3>(), symmetry);
    for (int i = 0; i < 7; ++i) {
      if (!changes[i]) continue;
      determined[i] = false;
      if (symmetric) applicable[i] = false;
    }
    if (symmetric && dq.segment<2>(1).norm() > 1e-3) symmetric_slides.push_back(dq.segment<2>(1));
  }
  // The decentration a symmetric design leaves meaningful: the part across its slides (a
  // torus: across its weaker meridian), none when the slides span the plane (a sphere).
  Eigen::Matrix2d slides = Eigen::Matrix2d::Zero();
  for (const Vec2& g : symmetric_slides) slides += g.normalized() * g.normalized().transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> slide_eig(slides);
  out.slide_rank = symmetric_slides.empty() ? 0
                         : slide_eig.eigenvalues()[0] > 1e-3 * slide_eig.eigenvalues()[1] ? 2
                                                                                          : 1;
  out.across = slide_eig.eigenvectors().col(0);  // smallest: across a single slide
  return out;
}

}  // namespace

Rigid3d ReadFixtureFile(const std::filesystem::path& path) {
  const nlohmann::json j = ReadJsonFile(path, input_kind::kFixture);
  const std::string where = path.string();
  if (!j.is_object())
    throw InvalidInputError(
        where + ": expected an object {\"design_from_machine\": 4x4 row-major matrix}");
  RejectDuplicateKeys(path);
  for (auto it = j.begin(); it != j.end(); ++it)
    if (it.key() != kFixtureField)
      throw InvalidInputError(Str(where, ": unknown field '", Excerpt(it.key()),
                                  "' (expected only design_from_machine)"));
  if (!j.contains(kFixtureField))
    throw InvalidInputError(where + ": missing field design_from_machine");
  const nlohmann::json& rows = j[kFixtureField];
  if (!rows.is_array() || rows.size() != 4)
    throw InvalidInputError(where + ": design_from_machine must be 4 rows of 4 numbers");
  Mat4 m;
  for (int r = 0; r < 4; ++r) {
    if (!rows[r].is_array() || rows[r].size() != 4)
      throw InvalidInputError(Str(where, ": design_from_machine row ", r, " needs 4 numbers"));
    for (int c = 0; c < 4; ++c) {
      const nlohmann::json& v = rows[r][c];
      if (!v.is_number())
        throw InvalidInputError(
            Str(where, ": design_from_machine[", r, "][", c, "] is not a number"));
      m(r, c) = v.get<double>();
      if (!std::isfinite(m(r, c)))  // JSON has no inf, but 1e999 parses to it
        throw InvalidInputError(
            Str(where, ": design_from_machine[", r, "][", c, "] is not finite"));
    }
  }
  return Rigid3d::FromMatrix4(m, where + ": design_from_machine", 1e-6);
}

const AxisToleranceTable& AnsiZ80AxisTable() {
  // ANSI Z80.1-2015, axis tolerance by cylinder power (public quick-reference summaries; the
  // standard derives it from the axis error that induces 0.12 D of cylinder).
  static const AxisToleranceTable table{0.12,
                                        {{0.25, 14.0},
                                         {0.50, 7.0},
                                         {0.75, 5.0},
                                         {1.50, 3.0},
                                         {std::numeric_limits<double>::infinity(), 2.0}}};
  return table;
}

double AxisToleranceDeg(const AxisToleranceTable& table, double cylinder_dpt) {
  if (!(cylinder_dpt >= table.min_cylinder_dpt)) return kNaN;
  for (const AxisToleranceRow& row : table.rows)
    if (cylinder_dpt <= row.max_cylinder_dpt) return row.limit_deg;
  return kNaN;
}

void PlacementOptions::Validate() const {
  if (!prp_mm.allFinite())
    throw InvalidInputError("--prp: the prism reference point must be finite (x,y in mm)");
  if (!(refractive_index > 1.0 && refractive_index < 3.0))
    throw InvalidInputError(
        Str("--index: the refractive index must be in (1, 3) (got ", refractive_index, ")"));
  auto limit = [](double v, const char* name) {
    if (std::isnan(v)) return;  // off
    if (!(v > 0) || !std::isfinite(v))
      throw InvalidInputError(Str(name, ": the limit must be positive or off (got ", v, ")"));
  };
  if (axis_limit_deg) limit(*axis_limit_deg, "axis_deg");
  limit(prism_limit_dpt, "prism_dpt");
  limit(decentration_limit_mm, "decentration_mm");
  limit(thickness_limit_mm, "thickness_mm");
  if (!(symmetry_radius_mm > 0) || !std::isfinite(symmetry_radius_mm))
    throw InvalidInputError(
        Str("placement symmetry radius must be positive (got ", symmetry_radius_mm, ")"));
  if (!(coverage_factor > 0) || !std::isfinite(coverage_factor))
    throw InvalidInputError(
        Str("placement coverage factor must be positive (got ", coverage_factor, ")"));
}

PlacementFit FitOf(const registration::ExactRefinementResult& refinement) {
  PlacementFit fit;
  fit.design_from_measurement = refinement.design_from_measurement;
  fit.covariance = refinement.covariance;
  fit.undetermined = refinement.undetermined;
  fit.characteristic_length_mm = refinement.characteristic_length_mm;
  return fit;
}

Placement ComputePlacement(const ExactSurface& design, const PlacementFit& fit,
                           const Rigid3d& design_from_machine, const PlacementOptions& options) {
  options.Validate();
  if (!fit.covariance.allFinite() || !(fit.characteristic_length_mm > 0))
    throw InvalidInputError("placement: the fit's covariance is not finite");
  Placement p;
  p.design_from_machine = design_from_machine;
  p.design_from_measurement = fit.design_from_measurement;
  p.made_from_design = design_from_machine * fit.design_from_measurement.Inverse();
  p.prp_mm = options.prp_mm;
  p.refractive_index = options.refractive_index;
  const Rigid3d& e = p.made_from_design;

  // The design at the PRP.
  PrpFrame prp;
  prp.xy = options.prp_mm;
  {
    SymmetryTestOptions symmetry;
    symmetry.radius_mm = options.symmetry_radius_mm;
    p.half_turn_symmetric = prp.half_turn = HasHalfTurnSymmetry(design, symmetry);
  }
  const FootPoint seed = design.Project(Vec3(prp.xy.x(), prp.xy.y(), 0.0));
  const PointAboveResult at = PointAbove(design, Rigid3d(), prp.xy, seed.uv);
  if (!at.found || !design.Contains(at.point.uv))
    throw InvalidInputError(Str("--prp ", prp.xy.x(), ",", prp.xy.y(),
                                ": the design's face has no point there"));
  prp.uv = at.point.uv;
  prp.z_mm = at.point.position.z();
  prp.normal = at.point.normal;
  const SurfaceCurvature k = design.Curvature(prp.uv);
  p.design_cylinder_dpt = (options.refractive_index - 1.0) * std::abs(k.k1 - k.k2) * 1000.0;
  double axis = std::atan2(k.dir2.y(), k.dir2.x()) * kDeg;
  while (axis < 0) axis += 180.0;
  while (axis >= 180.0) axis -= 180.0;
  p.design_axis_deg = axis;
  const Aabb box = design.Bounds();
  p.face_radius_mm = std::max({std::abs(box.min.x()), std::abs(box.min.y()), std::abs(box.max.x()),
                               std::abs(box.max.y())});

  // Values, the Jacobian with respect to the fit's left increment, and the covariance.
  const Quantities q = QuantitiesOf(design, prp, e);
  Eigen::Matrix<double, 7, 6> jac;
  for (int i = 0; i < 6; ++i) jac.col(i) = Derivative(design, prp, e, Vec6::Unit(i));
  const Eigen::Matrix<double, 7, 7> cov = jac * fit.covariance * jac.transpose();
  const Determination det = Classify(design, prp, e, fit, options.symmetry_radius_mm);
  const std::array<bool, 7>& determined = det.determined;
  const std::array<bool, 7>& applicable = det.applicable;
  const int slide_rank = det.slide_rank;
  const Vec2 across = det.across;
  auto figure = [&](double value, double u, bool det, bool app = true) {
    return PlacementFigure{value, det ? u : kNaN, det, app};
  };
  p.axis_error_deg = figure(q[0] * kDeg, std::sqrt(std::max(0.0, cov(0, 0))) * kDeg, determined[0],
                            applicable[0]);
  p.decentration_x_mm =
      figure(q[1], std::sqrt(std::max(0.0, cov(1, 1))), determined[1], applicable[1]);
  p.decentration_y_mm =
      figure(q[2], std::sqrt(std::max(0.0, cov(2, 2))), determined[2], applicable[2]);
  const Vec2 dec = q.segment<2>(1);
  // The magnitude is judged only where both components apply: a torus's decentration along its
  // weaker meridian is no error, so its decentration criterion is the stronger meridian's alone.
  // An undetermined direction that is no symmetry leaves the decentration undetermined.
  bool dec_det = true;
  for (int i : {1, 2})
    if (!determined[i] && applicable[i]) dec_det = false;
  if (slide_rank == 1 && dec_det) {
    p.decentration_mm = figure(std::abs(across.dot(dec)),
                               std::sqrt(std::max(0.0, across.dot(cov.block<2, 2>(1, 1) * across))),
                               true, true);
    p.decentration_across_symmetry = true;
  } else {
    p.decentration_mm = figure(dec.norm(), MagnitudeU(dec, cov.block<2, 2>(1, 1)),
                               dec_det && slide_rank == 0, slide_rank < 2);
  }
  p.thickness_error_mm =
      figure(q[3], std::sqrt(std::max(0.0, cov(3, 3))), determined[3], applicable[3]);
  const Vec3 pv = q.tail<3>();
  const Eigen::Matrix3d pc = cov.block<3, 3>(4, 4);
  const bool prism_det = determined[4] && determined[5] && determined[6];
  const bool prism_app = applicable[4] && applicable[5] && applicable[6];
  const double scale = 100.0 * (options.refractive_index - 1.0);
  const double tan_theta = pv.norm(), u_tan = MagnitudeU(pv, pc);
  p.prism_dpt = figure(scale * tan_theta, scale * u_tan, prism_det, prism_app);
  const double theta = std::atan(tan_theta), cos2 = std::cos(theta) * std::cos(theta);
  p.tilt_arcmin = figure(theta * kDeg * 60.0, u_tan * cos2 * kDeg * 60.0, prism_det, prism_app);
  double base = std::atan2(pv.y(), pv.x()) * kDeg;
  if (base < 0) base += 360.0;
  const Vec2 pxy = pv.head<2>();
  double base_u = 180.0;
  if (pxy.norm() > 0) {
    const Vec2 across(-pxy.y(), pxy.x());
    const Vec2 a = across.normalized();
    base_u = std::min(180.0, std::sqrt(std::max(0.0, a.dot(pc.topLeftCorner<2, 2>() * a))) /
                                 pxy.norm() * kDeg);
  }
  p.prism_base_deg = figure(pxy.norm() > 0 ? base : 0.0, base_u, prism_det, prism_app);

  // Criteria.
  const double k_u = options.coverage_factor;
  auto judge = [&](const char* name, const PlacementFigure& f, double limit, const char* what) {
    if (std::isnan(limit)) return;
    if (!f.applicable) {
      p.notes.push_back(Str(name, " not applicable: the design is its own image under a motion "
                                  "that changes the ", what, ", so no measurement determines it "
                                  "and no lens can be out of it (no criterion)"));
      return;
    }
    if (!f.determined) {
      p.criteria.push_back(Unjudged(name, limit, Str("these data cannot determine the ", what,
                                                     ": measure more of the lens's area")));
      return;
    }
    p.criteria.push_back(Judge(name, std::abs(f.value), limit, k_u * f.u, 1, 1));
  };
  double axis_limit = kNaN;
  if (options.axis_limit_deg) {
    axis_limit = *options.axis_limit_deg;
    if (std::isnan(axis_limit)) p.notes.push_back("axis_deg is off");
  } else {
    axis_limit = AxisToleranceDeg(AnsiZ80AxisTable(), p.design_cylinder_dpt);
    if (std::isnan(axis_limit))
      p.notes.push_back(Str("no axis criterion: the design's cylinder at the PRP is ",
                            Fixed(p.design_cylinder_dpt, 3), " D, below ",
                            Fixed(AnsiZ80AxisTable().min_cylinder_dpt, 2),
                            " D (ANSI Z80.1-2015 sets no axis tolerance there)"));
  }
  judge("axis_deg", p.axis_error_deg, axis_limit, "axis (twist about z)");
  judge("prism_dpt", p.prism_dpt, options.prism_limit_dpt, "prism");
  if (p.decentration_across_symmetry)
    p.notes.push_back("the design slides along itself in one direction (a torus along its "
                      "weaker meridian): decentration_mm judges the decentration across it");
  judge("decentration_mm", p.decentration_mm, options.decentration_limit_mm, "decentration");
  judge("thickness_mm", p.thickness_error_mm, options.thickness_limit_mm, "thickness");
  return p;
}

nlohmann::json PlacementJson(const Placement& p) {
  nlohmann::json j = nlohmann::json::object();
  j["design_from_machine"] = RigidJson(p.design_from_machine);
  j["made_from_design"] = RigidJson(p.made_from_design);
  j["prp_mm"] = {p.prp_mm.x(), p.prp_mm.y()};
  j["refractive_index"] = p.refractive_index;
  j["design_cylinder_dpt"] = Num(p.design_cylinder_dpt);
  PutFigure(j, "axis_error_deg", p.axis_error_deg);
  j["decentration_mm"] = {FigureJson(p.decentration_x_mm), FigureJson(p.decentration_y_mm)};
  j["decentration_mm_u"] = {
      p.decentration_x_mm.determined ? Num(p.decentration_x_mm.u) : nlohmann::json(),
      p.decentration_y_mm.determined ? Num(p.decentration_y_mm.u) : nlohmann::json()};
  j["decentration_mm_determined"] = {p.decentration_x_mm.determined,
                                     p.decentration_y_mm.determined};
  j["decentration_mm_applicable"] = {p.decentration_x_mm.applicable,
                                     p.decentration_y_mm.applicable};
  j["decentration_across_symmetry"] = p.decentration_across_symmetry;
  j["half_turn_symmetric"] = p.half_turn_symmetric;
  PutFigure(j, "decentration_magnitude_mm", p.decentration_mm);
  PutFigure(j, "thickness_error_mm", p.thickness_error_mm);
  PutFigure(j, "prism_dpt", p.prism_dpt);
  PutFigure(j, "prism_base_deg", p.prism_base_deg);
  PutFigure(j, "tilt_arcmin", p.tilt_arcmin);
  nlohmann::json criteria = nlohmann::json::array();
  for (const Criterion& c : p.criteria)
    criteria.push_back({{"name", c.name},
                        {"value", Num(c.value)},
                        {"limit", Num(c.limit)},
                        {"uncertainty", Num(c.uncertainty)},
                        {"verdict", ToString(c.verdict)},
                        {"note", c.note}});
  j["criteria"] = criteria;
  j["notes"] = p.notes;
  return j;
}

reports::PlacementPanelData PanelDataOf(const Placement& p) {
  reports::PlacementPanelData d;
  auto criterion = [&](const std::string& name) -> const Criterion* {
    for (const Criterion& c : p.criteria)
      if (c.name == name) return &c;
    return nullptr;
  };
  auto row = [&](const std::string& label, const std::string& value, const std::string& name,
                 const std::string& unit) {
    reports::PlacementPanelRow r{label, value, "", std::nullopt, true};
    if (const Criterion* c = criterion(name)) {
      r.limit = Fixed(c->limit, c->limit < 1 ? 2 : 1) + unit;
      r.verdict = c->verdict;
      r.evaluated = c->note.empty();
    }
    d.rows.push_back(r);
  };
  // The value to the decimals its uncertainty needs for one significant digit (at least
  // `decimals`, at most 2 more).
  auto value = [](const PlacementFigure& f, int decimals, const std::string& unit) {
    if (!f.applicable) return std::string("not applicable");
    if (!f.determined) return std::string("undetermined");
    if (f.u > 0 && std::isfinite(f.u))
      decimals = std::clamp(int(std::ceil(-std::log10(f.u) - 1e-9)), decimals, decimals + 2);
    return Signed(f.value, decimals) + " +- " + Fixed(f.u, decimals) + unit;
  };
  row("axis error", value(p.axis_error_deg, 2, " deg"), "axis_deg", " deg");
  row("decentration x", value(p.decentration_x_mm, 3, " mm"), "", "");
  row("decentration y", value(p.decentration_y_mm, 3, " mm"), "", "");
  row("|decentration|", value(p.decentration_mm, 3, " mm"), "decentration_mm", " mm");
  row("thickness error", value(p.thickness_error_mm, 3, " mm"), "thickness_mm", " mm");
  row("prism", value(p.prism_dpt, 3, " pdpt"), "prism_dpt", " pdpt");
  row("prism base", p.prism_base_deg.determined ? Fixed(p.prism_base_deg.value, 0) + " deg TABO"
                    : p.prism_base_deg.applicable ? "undetermined"
                                                  : "not applicable",
      "", "");
  row("tilt", value(p.tilt_arcmin, 2, " arcmin"), "", "");
  for (const Criterion& c : p.criteria)
    if (!c.note.empty()) d.notes.push_back(c.name + " not judged: " + c.note);
  for (const std::string& n : p.notes) d.notes.push_back(n);
  d.draw_axis = p.design_cylinder_dpt >= AnsiZ80AxisTable().min_cylinder_dpt &&
                p.axis_error_deg.determined;
  d.axis_error_deg = p.axis_error_deg.value;
  d.design_axis_deg = p.design_axis_deg;
  d.face_radius_mm = p.face_radius_mm > 0 ? p.face_radius_mm : 30.0;
  d.draw_decentration = p.decentration_x_mm.determined && p.decentration_y_mm.determined;
  if (!p.decentration_x_mm.applicable || !p.decentration_y_mm.applicable)
    d.decentration_missing = "not applicable";
  d.decentration_mm = Vec2(p.decentration_x_mm.value, p.decentration_y_mm.value);
  d.decentration_limit_mm = 0.0;
  if (const Criterion* c = criterion("decentration_mm")) d.decentration_limit_mm = c->limit;
  d.draw_prism = p.prism_dpt.determined && p.prism_dpt.value > 0;
  d.prism_dpt = p.prism_dpt.value;
  d.prism_base_deg = p.prism_base_deg.value;
  d.prp_mm = p.prp_mm;
  return d;
}

void ProbeRadiusOptions::Validate() const {
  if (!(warn_sigmas > 0) || !std::isfinite(warn_sigmas))
    throw InvalidInputError(Str("ProbeRadiusOptions.warn_sigmas must be positive (got ",
                                warn_sigmas, ")"));
  if (!(warn_min_mm >= 0) || !std::isfinite(warn_min_mm))
    throw InvalidInputError(
        Str("ProbeRadiusOptions.warn_min_mm must be >= 0 (got ", warn_min_mm, ")"));
  if (!(warn_min_explained >= 0 && warn_min_explained <= 1))
    throw InvalidInputError(Str("ProbeRadiusOptions.warn_min_explained must be in [0, 1] (got ",
                                warn_min_explained, ")"));
  if (max_iterations < 1)
    throw InvalidInputError(
        Str("ProbeRadiusOptions.max_iterations must be >= 1 (got ", max_iterations, ")"));
}

namespace {

// The warning of a diagnostic: rho differs from the given radius by more than its uncertainty
// allows and by more than the least difference worth a word, and the offset explains most of the
// residual above the noise (else a form error pulled rho, and the form figures say so).
std::string ProbeRadiusWarning(ProbeRadiusDiagnostic& d, const ProbeRadiusOptions& options) {
  const double diff = std::abs(d.radius_mm - d.given_radius_mm);
  const double noise2 = std::isfinite(d.noise_um) ? d.noise_um * d.noise_um : 0.0;
  const double above_given = d.rms_given_um * d.rms_given_um - noise2;
  const double above_fitted = std::max(0.0, d.rms_fitted_um * d.rms_fitted_um - noise2);
  d.explained_fraction = above_given > 0 ? std::clamp(1.0 - above_fitted / above_given, 0.0, 1.0)
                                         : 0.0;
  if (!d.converged || !(diff > options.warn_sigmas * d.u_mm) || !(diff > options.warn_min_mm) ||
      d.explained_fraction < options.warn_min_explained)
    return {};
  // Millimetres to three decimals, more when the uncertainty needs them to show a digit.
  const int decimals = d.u_mm > 0 ? std::clamp(int(std::ceil(-std::log10(d.u_mm) - 1e-9)), 3, 6) : 3;
  return Str("the points fit best with a probe radius of ", Fixed(d.radius_mm, decimals), " mm (±",
             Fixed(d.u_mm, decimals), "), not ", d.given_radius_mm, ": check --probe-radius");
}

}  // namespace

namespace {

// One Gauss-Newton fit of the centres' signed distances to the design minus an offset rho: the
// six pose DOFs, and rho too when `free_rho` (else rho stays the given radius).
struct OffsetFit {
  Rigid3d pose;
  double rho = 0;
  bool converged = false;
  std::string note;               // why not, when not converged
  int points_used = 0;
  double sigma2 = 0;              // residual variance (mm^2)
  double rho_variance_factor = 0; // (J^T J)^+ at rho: u(rho)^2 = sigma2 * this
  double rms_um = 0;              // RMS of the kept residuals at the last iteration
  std::vector<Vec3> kept_positions;
  std::vector<double> kept_residuals_um;
};

OffsetFit FitOffset(const ExactSurface& design, const std::vector<Vec3>& centres,
                    const Rigid3d& start, double rho, bool free_rho, int max_iterations) {
  using Vec7 = Eigen::Matrix<double, 7, 1>;
  using Mat7 = Eigen::Matrix<double, 7, 7>;
  OffsetFit out;
  out.pose = start;
  out.rho = rho;
  double length = 0;
  for (const Vec3& c : centres) length += (start * c).squaredNorm();
  length = std::max(1.0, std::sqrt(length / double(centres.size())));
  std::vector<Vec3> queries(centres.size());
  std::vector<Vec2> seeds(centres.size(), Vec2::Zero());
  std::vector<char> have_seed(centres.size(), 0);
  for (int iter = 0; iter < max_iterations; ++iter) {
    for (size_t i = 0; i < centres.size(); ++i) queries[i] = out.pose * centres[i];
    const std::vector<FootPoint> feet =
        registration::ProjectSeeded(design, queries, seeds, have_seed, 0);
    // Residuals of the usable points, and a 5-sigma (MAD) trim so a spike cannot pull rho.
    std::vector<size_t> used;
    std::vector<double> r;
    for (size_t i = 0; i < feet.size(); ++i) {
      have_seed[i] = feet[i].converged;
      seeds[i] = feet[i].uv;
      if (!feet[i].converged || !feet[i].inside) continue;
      used.push_back(i);
      r.push_back(feet[i].signed_distance_mm - out.rho);
    }
    // At least half the points on the face: a pose that slid off it cannot tell a radius.
    if (used.size() < 8 || 2 * used.size() < centres.size()) {
      out.converged = false;
      out.note = Str("only ", used.size(), " of ", centres.size(),
                     " points lie on the design's face at the pose: no radius fitted");
      return out;
    }
    double med = 0;
    const double cut = std::max(5e-5, 5 * MadSigma(r, &med));
    Mat7 h = Mat7::Zero();
    Vec7 g = Vec7::Zero();
    double sq = 0;
    int n = 0;
    out.kept_positions.clear();
    out.kept_residuals_um.clear();
    for (size_t k = 0; k < used.size(); ++k) {
      if (std::abs(r[k] - med) > cut) continue;
      out.kept_positions.push_back(queries[used[k]]);
      out.kept_residuals_um.push_back(r[k] * 1e3);
      const FootPoint& f = feet[used[k]];
      Vec7 j;
      j << queries[used[k]].cross(f.normal) / length, f.normal, free_rho ? -1.0 : 0.0;
      h.noalias() += j * j.transpose();
      g.noalias() += r[k] * j;
      sq += r[k] * r[k];
      ++n;
    }
    // Minimum-norm step: the pose directions a symmetric design leaves free stay where they are
    // (and a fixed rho, whose column is zero).
    const Eigen::SelfAdjointEigenSolver<Mat7> eig(h);
    const double threshold = 1e-8 * std::max(eig.eigenvalues()[6], 0.0);
    Mat7 pinv = Mat7::Zero();
    int rank = 0;
    for (int k = 0; k < 7; ++k)
      if (eig.eigenvalues()[k] > threshold) {
        const Vec7 v = eig.eigenvectors().col(k);
        pinv += v * v.transpose() / eig.eigenvalues()[k];
        ++rank;
      }
    const Vec7 step = -pinv * g;
    out.sigma2 = sq / std::max(1, n - rank);
    out.rho_variance_factor = pinv(6, 6);
    out.points_used = n;
    out.rms_um = n > 0 ? std::sqrt(sq / n) * 1e3 : 0.0;
    out.pose = Rigid3d(RotationFromVector(step.head<3>() / length), step.segment<3>(3)) * out.pose;
    out.rho += step[6];
    // Converged on a step below 0.1 nm (the Gauss-Newton steps shrink quadratically here: one
    // more pass over every point only confirmed the last).
    if (step.norm() < 1e-7) {
      out.converged = true;
      return out;
    }
  }
  out.note = Str("no convergence in ", max_iterations, " iterations");
  return out;
}

}  // namespace

ProbeRadiusDiagnostic DiagnoseProbeRadius(const ExactSurface& design,
                                          const std::vector<Vec3>& all_centres,
                                          const Rigid3d& design_from_measurement,
                                          double given_radius_mm,
                                          const ProbeRadiusOptions& options) {
  options.Validate();
  if (all_centres.empty()) throw InvalidInputError("probe-radius diagnostic: no points");
  for (const Vec3& c : all_centres)
    if (!c.allFinite()) throw InvalidInputError("probe-radius diagnostic: a point is not finite");
  ProbeRadiusDiagnostic out;
  out.given_radius_mm = given_radius_mm;
  size_t stride = 1;
  const std::vector<Vec3> thinned = registration::ThinByStride(all_centres, options.max_points, &stride);
  const std::vector<Vec3>& centres = stride == 1 ? all_centres : thinned;
  if (stride > 1)
    LogDebug("probe-radius diagnostic: one centre in ", stride, " of ", all_centres.size());
  // The pose alone with the given radius (the check's own fit, redone on the centres so that
  // both fits measure the same residuals), then the pose and the offset from there: what the
  // offset adds to the pose is what it explains.
  const OffsetFit pose_only = FitOffset(design, centres, design_from_measurement, given_radius_mm,
                                        false, options.max_iterations);
  const OffsetFit joint = FitOffset(design, centres, pose_only.pose, given_radius_mm, true,
                                    options.max_iterations);
  out.converged = joint.converged;
  out.note = joint.note;
  out.points_used = joint.points_used;
  out.radius_mm = joint.rho;
  out.u_mm = std::sqrt(std::max(0.0, joint.sigma2 * joint.rho_variance_factor));
  out.rms_given_um = pose_only.rms_um;
  out.rms_fitted_um = joint.rms_um;
  out.noise_um = metrology::LocalNoise(joint.kept_positions, joint.kept_residuals_um, 8);
  out.warning = ProbeRadiusWarning(out, options);
  return out;
}

nlohmann::json ProbeRadiusJson(const ProbeRadiusDiagnostic& d) {
  return {{"best_fit_radius_mm", Num(d.radius_mm)},
          {"best_fit_radius_mm_u", Num(d.u_mm)},
          {"given_radius_mm", d.given_radius_mm},
          {"points_used", d.points_used},
          {"converged", d.converged},
          {"rms_given_radius_um", Num(d.rms_given_um)},
          {"rms_fitted_radius_um", Num(d.rms_fitted_um)},
          {"noise_um", Num(d.noise_um)},
          {"explained_fraction", Num(d.explained_fraction)},
          {"note", d.note},
          {"warning", d.warning.empty() ? nlohmann::json() : nlohmann::json(d.warning)}};
}

}  // namespace lensqc::qc
