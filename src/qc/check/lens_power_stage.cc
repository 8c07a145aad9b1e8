#include "qc/check/lens_power_stage.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "nurbs/sample_designs.h"
#include "qc/lens/json_io.h"
#include "reports/lens_power_panel.h"
#include "reports/page.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// A sphere's exact B-spline needs its patch inside the sphere's equator (sample_designs.h): the
// patch covers a blank of up to 80 mm, which holds every chief ray of a 70 mm lens.
constexpr double kMinFrontRadiusMm = 25.0;

// The front as an exact surface in the lens frame: nurbs' exact sphere, convex seen from +z for
// R > 0; for R < 0 its mirror in z (concave seen from +z), which nurbs gives as a back sample.
std::shared_ptr<const ExactSurface> FrontSphere(double radius_mm) {
  if (!std::isfinite(radius_mm) || std::abs(radius_mm) < kMinFrontRadiusMm)
    throw InvalidInputError(Str("--front-radius-mm must be at least ", kMinFrontRadiusMm,
                                " mm in magnitude (a spectacle lens's front), got ", radius_mm));
  nurbs::SampleDesignSpec s;
  s.kind = nurbs::SampleDesignKind::kSphere;
  s.radius_mm = std::abs(radius_mm);
  s.side = radius_mm > 0 ? nurbs::SampleSide::kFront : nurbs::SampleSide::kBack;
  s.blank_diameter_mm = std::min(80.0, 2 * (s.radius_mm - 1.5));
  return nurbs::MakeSampleDesign(s);
}

// z (lens frame) where the line along z through `xy_mm` meets a surface; `what` names it.
double ZAt(const ExactSurface& s, const SurfaceFrame& frame, const Vec2& xy_mm,
           const std::string& what) {
  try {
    return IntersectSurface(s, frame, Vec3(xy_mm.x(), xy_mm.y(), 100.0), -Vec3::UnitZ())
        .position_mm.z();
  } catch (const SolverError&) {
    throw InvalidInputError(Str(what, ": no surface point on the line along z through the PRP (",
                                xy_mm.x(), ", ", xy_mm.y(), ") mm"));
  }
}

// A rigid motion of the design frame seen in the lens frame (mirrored in z): M E M, M = diag(1,
// 1, -1); its quaternion (w, x, y, z) becomes (w, -x, -y, z).
Rigid3d MirroredInZ(const Rigid3d& e) {
  const Eigen::Quaterniond& q = e.rotation;
  return Rigid3d(Eigen::Quaterniond(q.w(), -q.x(), -q.y(), q.z()),
                 Vec3(e.translation.x(), e.translation.y(), -e.translation.z()));
}

// Where the back sits: mirrored in z (its design frame is make-sample --side back's), moved by
// E (made = E * design in the design frame) when given, then along z so that the lens is
// `thickness_mm` thick along z at `at_mm` (NaN: where the design files put it).
SurfaceFrame BackFrame(const OtherSurface& other, const ExactSurface& back, const Vec2& at_mm,
                       double thickness_mm, const std::optional<Rigid3d>& made_from_design) {
  SurfaceFrame frame;
  frame.mirrored_in_z = true;
  if (made_from_design) frame.lens_from_surface = MirroredInZ(*made_from_design);
  if (std::isnan(thickness_mm)) return frame;
  const double front_z = ZAt(*other.surface, other.frame, at_mm, other.source);
  const double back_z = ZAt(back, frame, at_mm, "the design");
  frame.lens_from_surface.translation.z() += front_z - thickness_mm - back_z;
  return frame;
}

// The prescription at a point: the distance power, at the NRP with the addition on the sphere.
SphereCylinder RxAt(const Prescription& rx, const std::string& point) {
  SphereCylinder sc = rx.distance;
  if (point == "NRP" && rx.addition_dpt) sc.sphere_dpt += *rx.addition_dpt;
  return sc;
}

// The prescription the lens is judged against: the compensated one where given (header).
const std::optional<Prescription>& JudgedRx(const LensPowerInput& in) {
  return in.rx_compensated ? in.rx_compensated : in.rx;
}

// The two lenses the stage reads: the design lens (the files' thickness, else the gauge's) and
// the made lens (the made thickness; for its prism the back where the fixture's E puts it).
struct LensGeometry {
  const OtherSurface* front = nullptr;
  const ExactSurface* back = nullptr;
  SurfaceFrame design_back, made_back, made_back_posed;
  double made_thickness_mm = 0;
  double made_thickness_u_mm = 0;  // its standard uncertainty (k = 1)
};

// The reading at one reference point; `error` the made back's surface power error there.
LensPointReading ReadPoint(const std::string& name, const Vec2& xy, const LensGeometry& g,
                           const PointPower* error, const LensPowerInput& in) {
  const double n = in.refractive_index;
  const ExactSurface& front = *g.front->surface;
  const ExactLensPoint design =
      PowerThroughLens(front, g.front->frame, *g.back, g.design_back, xy, n);
  const ExactLensPoint made = PowerThroughLens(front, g.front->frame, *g.back, g.made_back, xy, n);
  LensPointReading out;
  out.name = name;
  out.xy_mm = xy;
  out.design_dpt = design.power_dpt;
  out.design = ToSphereCylinder(out.design_dpt, CylinderForm::kMinus);
  out.prism = design.prism;
  out.made_prism =
      in.made_from_design
          ? PowerThroughLens(front, g.front->frame, *g.back, g.made_back_posed, xy, n).prism
          : made.prism;
  out.thickness_mm = made.thickness_mm;
  out.made_known = error && error->fitted;
  // Fv is linear in F2, and the back's F2 is its own-side surface power as it is (header).
  out.made_dpt = out.made_known ? Mat2(made.power_dpt + MatrixOfPowerVector(error->error.delta))
                                : Mat2::Constant(kNaN);
  out.made = out.made_known ? ToSphereCylinder(out.made_dpt, CylinderForm::kMinus)
                            : SphereCylinder{kNaN, kNaN, kNaN};
  const std::optional<Prescription>& rx = JudgedRx(in);
  if (rx) {
    out.design_vs_rx = ComparePower(out.design_dpt, RxAt(*rx, name));
    if (out.made_known) out.made_vs_rx = ComparePower(out.made_dpt, RxAt(*rx, name));
  }
  if (out.made_known) {
    // The front's tangent-plane curvature where the chief ray meets it (1/m, lens convention).
    const Mat2 k1 = 1000.0 * made.front.curvature_per_mm;
    const Mat2 k2 = MatrixOfPowerVector(error->design_vector) / (1.0 - n);
    const PowerVectorUncertainty u_surface{error->u_mean_sphere_dpt, error->u_j0_dpt,
                                           error->u_j45_dpt};
    // The thickness's and the index's shares by the on-axis formula's derivatives with the
    // local curvatures (BackVertexSensitivities), in quadrature with the surface's.
    out.u = LensPowerUncertaintyOf(
        u_surface, BackVertexSensitivities(k1, k2, g.made_thickness_mm, n), g.made_thickness_u_mm,
        in.refractive_index_u, rx ? rx->distance.cylinder_dpt : 0.0);
  }
  return out;
}

const PointPower* ErrorAt(const ReferencePowerResult& rp, const std::string& name) {
  for (const PointPower& p : rp.points)
    if (p.name == name) return &p;
  return nullptr;
}

// The made lens against the prescription (LensPowerCriteria), names prefixed "lens."; the design
// lens at the DRP against it with no guard band, names prefixed "design_rx.".
void Judge(const LensPowerInput& in, LensPowerResult& r) {
  const LensPointReading* drp = r.Find("DRP");
  const LensPointReading* nrp = r.Find("NRP");
  const Prescription& rx = *JudgedRx(in);
  LensPowerJudgeInput design;
  design.rx = rx;
  design.standard = in.standard;
  design.lens_type = in.lens_type;
  design.drp_power_dpt = drp->design_dpt;
  for (Criterion c : LensPowerCriteria(design)) {
    if (c.name.rfind("DRP.", 0) != 0) continue;  // the design check is the DRP's power only
    c.name = "design_rx." + c.name;
    if (c.verdict == Verdict::kFail) r.design_gives_rx = false;
    r.design_criteria.push_back(std::move(c));
  }
  if (!r.design_gives_rx)
    r.notes.push_back(Str("the design does not give the ",
                          in.rx_compensated ? "compensated prescription " : "prescription ",
                          FormatPrescription(rx),
                          ": the design lens reads ", drp->design.sphere_dpt, " ",
                          drp->design.cylinder_dpt, " x ", drp->design.axis_deg, " at the DRP"));
  if (!drp->made_known) {
    r.criteria.push_back(Unjudged("lens.DRP.sphere_error_dpt", kNaN,
                                  "the made back's power could not be fitted at the DRP"));
    return;
  }
  LensPowerJudgeInput made = design;
  made.drp_power_dpt = drp->made_dpt;
  if (nrp && nrp->made_known) made.nrp_power_dpt = nrp->made_dpt;
  made.prp_prism = r.prp_prism;
  made.u = drp->u;
  made.u.prism_dpt = in.made_from_design ? in.fixture_prism_u_dpt : 0.0;
  // The addition's u is the reference-point fit's (NaN without an NRP, where no addition is
  // judged: 0 there).
  const double u_add = in.reference_power->u_addition_error_dpt;
  made.u.addition_dpt = std::isfinite(u_add) ? u_add : 0.0;
  for (Criterion c : LensPowerCriteria(made)) {
    c.name = "lens." + c.name;
    r.criteria.push_back(std::move(c));
  }
}

nlohmann::json PointJson(const LensPointReading& p) {
  nlohmann::json j;
  j["x_mm"] = Num(p.xy_mm.x());
  j["y_mm"] = Num(p.xy_mm.y());
  j["sphere_dpt"] = Num(p.made.sphere_dpt);
  j["cylinder_dpt"] = Num(p.made.cylinder_dpt);
  j["axis_deg"] = Num(p.made.axis_deg);
  j["design_sphere_dpt"] = Num(p.design.sphere_dpt);
  j["design_cylinder_dpt"] = Num(p.design.cylinder_dpt);
  j["design_axis_deg"] = Num(p.design.axis_deg);
  j["prism_dpt"] = Num(p.made_prism.prism_dpt);
  j["prism_base_deg"] = Num(p.made_prism.base_deg);
  j["design_prism_dpt"] = Num(p.prism.prism_dpt);
  j["design_prism_base_deg"] = Num(p.prism.base_deg);
  j["thickness_mm"] = Num(p.thickness_mm);
  if (p.design_vs_rx) {
    j["design_sphere_error_dpt"] = Num(p.design_vs_rx->sphere_error_dpt);
    j["design_cylinder_error_dpt"] = Num(p.design_vs_rx->cylinder_error_dpt);
    j["design_axis_error_deg"] = Num(p.design_vs_rx->axis_error_deg);
  }
  if (p.made_vs_rx) {
    j["sphere_error_dpt"] = Num(p.made_vs_rx->sphere_error_dpt);
    j["cylinder_error_dpt"] = Num(p.made_vs_rx->cylinder_error_dpt);
    j["axis_error_deg"] = Num(p.made_vs_rx->axis_error_deg);
    j["meridian_error_dpt"] = Num(p.made_vs_rx->meridian_error_dpt);
    j["sphere_u_dpt"] = Num(p.u.sphere_dpt);
    j["cylinder_u_dpt"] = Num(p.u.cylinder_dpt);
    j["axis_u_deg"] = Num(p.u.axis_deg);
  }
  return j;
}

}  // namespace

const LensPointReading* LensPowerResult::Find(const std::string& name) const {
  for (const LensPointReading& p : points)
    if (p.name == name) return &p;
  return nullptr;
}

OtherSurface SphericalFront(double radius_mm) {
  OtherSurface o;
  o.surface = FrontSphere(radius_mm);
  o.source = Str("--front-radius-mm ", radius_mm);
  o.front_radius_mm = radius_mm;
  return o;
}

OtherSurface OtherSurfaceFromDesign(std::shared_ptr<const ExactSurface> surface,
                                    std::string source) {
  OtherSurface o;
  o.surface = std::move(surface);
  o.frame.mirrored_in_z = true;
  o.source = std::move(source);
  o.carries_thickness = true;
  return o;
}

OtherSurface ReadOtherSurface(double front_radius_mm, const std::filesystem::path& other_design,
                              std::optional<int> other_face, const nurbs::Design& design) {
  if (!std::isnan(front_radius_mm)) return SphericalFront(front_radius_mm);
  const bool own_file = other_design.empty();
  const std::filesystem::path path = own_file ? design.path : other_design;
  const std::string flag = own_file ? "--other-face" : "--other-design";
  nurbs::DesignReadOptions options;
  options.face = other_face;
  nurbs::Design other;
  try {
    other = nurbs::ReadDesign(path, options);
  } catch (const InvalidInputError& e) {
    throw InvalidInputError(Str(flag, ": ", e.what()));
  } catch (const IoError& e) {
    throw IoError(Str(flag, ": ", e.what()));
  }
  if (other.face_index == design.face_index &&
      std::filesystem::weakly_canonical(path) == std::filesystem::weakly_canonical(design.path))
    throw InvalidInputError(Str(flag, ": ", path.string(), " face ", other.face_index,
                                " is the design's own face (the measured back): name the lens's "
                                "other face with --other-face K"));
  return OtherSurfaceFromDesign(other.surface,
                                Str(flag, " ", path.string(), " face ", other.face_index));
}

void AdoptFixture(const Placement& placement, LensPowerInput& in) {
  in.made_from_design = placement.made_from_design;
  in.fixture_thickness_error_mm =
      placement.thickness_error_mm.determined ? placement.thickness_error_mm.value : kNaN;
  in.fixture_prism_u_dpt = placement.prism_dpt.u;
  in.fixture_thickness_u_mm = placement.thickness_error_mm.u;
}

namespace {

// The made thickness's standard uncertainty and its source (LensPowerInput::thickness_u_mm).
void ThicknessUncertaintyOf(const LensPowerInput& in, LensPowerResult& r) {
  for (double v : {in.thickness_u_mm, in.refractive_index_u, in.thickness_tolerance_mm})
    if (!std::isnan(v) && !(std::isfinite(v) && v >= 0))
      throw InvalidInputError(Str("lens power: thickness and index uncertainties must be finite "
                                  "and >= 0, got ", v));
  r.refractive_index_u = in.refractive_index_u;
  if (!std::isnan(in.thickness_u_mm)) {
    r.thickness_u_mm = in.thickness_u_mm;
    r.thickness_u_source = "given";
  } else if (r.thickness_source == "gauge") {
    r.thickness_u_mm = kGaugeThicknessUMm;
    r.thickness_u_source = "gauge (default)";
  } else if (r.thickness_source == "design+fixture") {
    r.thickness_u_mm = in.fixture_thickness_u_mm;
    r.thickness_u_source = "fixture";
  } else {
    // Nothing measured the made thickness: anywhere within the tolerance, uniformly.
    r.thickness_u_mm = in.thickness_tolerance_mm / std::sqrt(3.0);
    r.thickness_u_source = "thickness tolerance / sqrt 3";
  }
}

// The design's thickness, the made lens's and where it came from (header).
void ThicknessOf(const LensPowerInput& in, const Vec2& at_mm, LensPowerResult& r) {
  if (in.other.carries_thickness) {
    const SurfaceFrame as_written = BackFrame(in.other, *in.back, at_mm, kNaN, std::nullopt);
    r.design_thickness_mm = ZAt(*in.other.surface, in.other.frame, at_mm, in.other.source) -
                            ZAt(*in.back, as_written, at_mm, "the design");
    if (!(r.design_thickness_mm > 0))
      throw InvalidInputError(Str(
          in.other.source, ": the other surface is not on the material side of the design's face "
          "at the PRP (the lens would be ", r.design_thickness_mm, " mm thick): in the design "
          "files' coordinates (the back's, make-sample --side back's frame) the front lies below "
          "the back"));
  }
  if (in.gauge_thickness_mm) {
    if (!(*in.gauge_thickness_mm > 0))
      throw InvalidInputError(
          Str("--centre-thickness-mm must be > 0 mm, got ", *in.gauge_thickness_mm));
    r.thickness_mm = *in.gauge_thickness_mm;
    r.thickness_source = "gauge";
  } else if (in.other.carries_thickness) {
    const bool fixture = in.made_from_design && std::isfinite(in.fixture_thickness_error_mm);
    r.thickness_mm = r.design_thickness_mm + (fixture ? in.fixture_thickness_error_mm : 0.0);
    r.thickness_source = fixture ? "design+fixture" : "design";
    if (in.made_from_design && !fixture)
      r.notes.push_back("the fixture's thickness error is undetermined: the design's thickness");
  } else {
    throw InvalidInputError("--front-radius-mm needs --centre-thickness-mm (a spherical front "
                            "carries no thickness)");
  }
  if (!(r.thickness_mm > 0))
    throw InvalidInputError(Str("the made lens would be ", r.thickness_mm, " mm thick at the PRP (",
                                r.thickness_source, ")"));
  ThicknessUncertaintyOf(in, r);
}

// The mean power-vector error of the back's points within `radius_mm` of `xy` (NaN m_dpt with
// fewer than 3).
PowerVector MeanErrorNear(const SurfaceErrorField& f, const Vec2& xy, double radius_mm) {
  PowerVector sum;
  size_t count = 0;
  for (size_t i = 0; i < f.positions_mm->size(); ++i) {
    const Vec3& p = (*f.positions_mm)[i];
    if ((Vec2(p.x(), p.y()) - xy).squaredNorm() > radius_mm * radius_mm) continue;
    const double m = (*f.mean_sphere_dpt)[i], j0 = (*f.j0_dpt)[i], j45 = (*f.j45_dpt)[i];
    if (!std::isfinite(m) || !std::isfinite(j0) || !std::isfinite(j45)) continue;
    sum.m_dpt += m, sum.j0_dpt += j0, sum.j45_dpt += j45;
    ++count;
  }
  if (count < 3) return PowerVector{kNaN, kNaN, kNaN};
  const double k = 1.0 / static_cast<double>(count);
  return PowerVector{sum.m_dpt * k, sum.j0_dpt * k, sum.j45_dpt * k};
}

// The grid (LensPowerGrid) over the aperture: the design lens and the made lens at each node.
LensPowerGrid ComputeGrid(const LensPowerInput& in, const LensGeometry& g) {
  const SurfaceErrorField& f = *in.surface_errors;
  if (!f.positions_mm || !f.mean_sphere_dpt || !f.j0_dpt || !f.j45_dpt ||
      f.mean_sphere_dpt->size() != f.positions_mm->size() ||
      f.j0_dpt->size() != f.positions_mm->size() || f.j45_dpt->size() != f.positions_mm->size())
    throw InvalidInputError("lens power grid: the surface error field's sizes differ");
  if (!(in.grid_step_mm > 0)) throw InvalidInputError("lens power grid: the step must be > 0 mm");
  LensPowerGrid grid;
  grid.step_mm = in.grid_step_mm;
  const int half = static_cast<int>(std::floor(in.aperture_radius_mm / in.grid_step_mm));
  double max_s = 0, max_c = 0;
  for (int iy = half; iy >= -half; --iy)
    for (int ix = -half; ix <= half; ++ix) {
      const Vec2 xy(ix * in.grid_step_mm, iy * in.grid_step_mm);
      if (xy.norm() > in.aperture_radius_mm) continue;
      double ds = kNaN, dc = kNaN, s = kNaN, c = kNaN;
      const PowerVector e = MeanErrorNear(f, xy, 0.5 * in.grid_step_mm);
      try {
        const ExactLensPoint design = PowerThroughLens(*g.front->surface, g.front->frame, *g.back,
                                                       g.design_back, xy, in.refractive_index);
        const SphereCylinder sc = ToSphereCylinder(design.power_dpt, CylinderForm::kMinus);
        s = sc.sphere_dpt, c = sc.cylinder_dpt;
        if (std::isfinite(e.m_dpt)) {
          const ExactLensPoint made = PowerThroughLens(*g.front->surface, g.front->frame, *g.back,
                                                       g.made_back, xy, in.refractive_index);
          const PowerComparison cmp =
              ComparePower(Mat2(made.power_dpt + MatrixOfPowerVector(e)), sc);
          ds = cmp.sphere_error_dpt, dc = cmp.cylinder_error_dpt;
          max_s = std::max(max_s, std::abs(ds)), max_c = std::max(max_c, std::abs(dc));
          ++grid.known;
        }
      } catch (const SolverError&) {
        // A chief ray that misses a surface near the aperture's edge: no value there.
      }
      grid.xy_mm.push_back(xy);
      grid.design_sphere_dpt.push_back(s);
      grid.design_cylinder_dpt.push_back(c);
      grid.sphere_error_dpt.push_back(ds);
      grid.cylinder_error_dpt.push_back(dc);
    }
  if (grid.known) grid.max_abs_sphere_error_dpt = max_s, grid.max_abs_cylinder_error_dpt = max_c;
  return grid;
}

// The grid against the DRP's tolerances (LensPowerGrid::sphere_limit_dpt), after the judgement.
void GridAgainstLimits(const std::vector<Criterion>& criteria, LensPowerGrid& grid) {
  for (const Criterion& c : criteria) {
    if (c.name == "lens.DRP.sphere_error_dpt") grid.sphere_limit_dpt = c.limit;
    if (c.name == "lens.DRP.cylinder_error_dpt") grid.cylinder_limit_dpt = c.limit;
  }
  for (size_t i = 0; i < grid.xy_mm.size(); ++i) {
    // NaN compares false: unknown nodes and absent limits count nothing.
    if (std::abs(grid.sphere_error_dpt[i]) > grid.sphere_limit_dpt) ++grid.nodes_over_sphere_limit;
    if (std::abs(grid.cylinder_error_dpt[i]) > grid.cylinder_limit_dpt)
      ++grid.nodes_over_cylinder_limit;
  }
}

}  // namespace

LensPowerResult ComputeLensPower(const LensPowerInput& in) {
  if (!in.back || !in.reference_power || !in.other.surface)
    throw InvalidInputError("lens power: no design surface, other surface or reference-point power");
  if (!ErrorAt(*in.reference_power, "DRP"))
    throw InvalidInputError(Str("the other surface (", in.other.source,
                                ") needs --reference-points with a DRP (the lens's power is read "
                                "there)"));
  // The thickness is the gauge's at the PRP: the reference points' PRP where given, else --prp.
  const PointPower* prp_point = ErrorAt(*in.reference_power, "PRP");
  const Vec2 thickness_at_mm = prp_point ? prp_point->xy_mm : in.prp_mm;
  LensPowerResult r;
  ThicknessOf(in, thickness_at_mm, r);
  LensGeometry g;
  g.front = &in.other;
  g.back = in.back;
  g.made_thickness_mm = r.thickness_mm;
  g.made_thickness_u_mm = r.thickness_u_mm;
  g.design_back = BackFrame(in.other, *in.back, thickness_at_mm,
                            in.other.carries_thickness ? kNaN : r.thickness_mm, std::nullopt);
  g.made_back = BackFrame(in.other, *in.back, thickness_at_mm, r.thickness_mm, std::nullopt);
  if (in.made_from_design)
    g.made_back_posed =
        BackFrame(in.other, *in.back, thickness_at_mm, r.thickness_mm, in.made_from_design);
  r.other_source = in.other.source;
  r.front_radius_mm = in.other.front_radius_mm;
  r.refractive_index = in.refractive_index;
  r.rx = in.rx;
  r.rx_compensated = in.rx_compensated;
  r.judged_against = in.rx_compensated ? "compensated" : in.rx ? "prescription" : "";
  r.made_pose_known = in.made_from_design.has_value();
  r.convention =
      "back vertex power of a narrow pencil, the focimeter's way (the back on the stop, the beam "
      "along the back's normal); sphere, cylinder (minus form), axis TABO seen from the front; the "
      "design face is the back in make-sample --side back's frame (mirrored in z, x and y the "
      "lens's), the other surface in the same coordinates; made = the lens at the made thickness "
      "+ the back's fitted surface power error; prism from both surfaces' normals";
  for (const std::string name : {"DRP", "NRP", "PRP"}) {
    const PointPower* error = ErrorAt(*in.reference_power, name);
    if (error) r.points.push_back(ReadPoint(name, error->xy_mm, g, error, in));
  }
  const LensPointReading* drp = r.Find("DRP");
  const LensPointReading* nrp = r.Find("NRP");
  const LensPointReading* prp = r.Find("PRP");
  r.prp_prism = (prp ? prp : drp)->made_prism;
  r.design_prp_prism = (prp ? prp : drp)->prism;
  auto mean_dpt = [](const Mat2& f) { return PowerVectorOf(f).m_dpt; };
  if (nrp) {
    r.design_addition_dpt = mean_dpt(nrp->design_dpt) - mean_dpt(drp->design_dpt);
    if (nrp->made_known && drp->made_known)
      r.made_addition_dpt = mean_dpt(nrp->made_dpt) - mean_dpt(drp->made_dpt);
  }
  const std::optional<Prescription>& rx = JudgedRx(in);
  if (rx && rx->addition_dpt) r.addition_error_dpt = r.made_addition_dpt - *rx->addition_dpt;
  if (in.surface_errors) r.grid = ComputeGrid(in, g);
  // The judgement first, so that the design's finding is the first note: it says what the
  // making cannot repair.
  if (rx) {
    Judge(in, r);
    if (r.grid) GridAgainstLimits(r.criteria, *r.grid);
  } else {
    r.notes.push_back("no prescription was given (--rx): the lens's power is reported, not judged");
  }
  if (in.rx_compensated)
    r.notes.push_back(Str("judged against the compensated prescription ",
                          FormatPrescription(*in.rx_compensated),
                          in.rx ? Str(" (the prescription ", FormatPrescription(*in.rx),
                                      " is recorded)")
                                : std::string()));
  if (!prp)
    r.notes.push_back("no PRP among the reference points: the prism is the DRP's");
  if (!in.made_from_design)
    r.notes.push_back(
        "without a fixture the best fit hides a prism and an axis made into the lens: the made "
        "lens's prism is the design lens's at the made thickness, its axis error only what the "
        "back's own form shows");
  return r;
}

nlohmann::json LensPowerJson(const LensPowerResult& r) {
  nlohmann::json j;
  for (const LensPointReading& p : r.points) j["points"][p.name] = PointJson(p);
  j["design_addition_dpt"] = Num(r.design_addition_dpt);
  j["addition_dpt"] = Num(r.made_addition_dpt);
  j["addition_error_dpt"] = Num(r.addition_error_dpt);
  j["prism_dpt"] = r.prp_prism ? Num(r.prp_prism->prism_dpt) : nlohmann::json();
  j["prism_base_deg"] = r.prp_prism ? Num(r.prp_prism->base_deg) : nlohmann::json();
  j["design_prism_dpt"] = r.design_prp_prism ? Num(r.design_prp_prism->prism_dpt) : nlohmann::json();
  j["prism_from"] = r.made_pose_known ? "both surfaces' normals, the back where the fixture puts it"
                                      : "the design lens (no fixture: the best fit hides a made-in prism)";
  j["other_surface"] = r.other_source;
  j["front_radius_mm"] = Num(r.front_radius_mm);
  j["design_thickness_mm"] = Num(r.design_thickness_mm);
  j["thickness_mm"] = Num(r.thickness_mm);
  j["thickness_source"] = r.thickness_source;
  j["thickness_u_mm"] = Num(r.thickness_u_mm);
  j["thickness_u_source"] = r.thickness_u_source;
  j["refractive_index"] = Num(r.refractive_index);
  j["refractive_index_u"] = Num(r.refractive_index_u);
  j["prescription"] = r.rx ? nlohmann::json(FormatPrescription(*r.rx)) : nlohmann::json();
  j["compensated_prescription"] =
      r.rx_compensated ? nlohmann::json(FormatPrescription(*r.rx_compensated)) : nlohmann::json();
  j["judged_against"] = r.judged_against.empty() ? nlohmann::json() : nlohmann::json(r.judged_against);
  j["design_gives_prescription"] =
      r.judged_against.empty() ? nlohmann::json() : nlohmann::json(r.design_gives_rx);
  j["convention"] = r.convention;
  j["notes"] = r.notes;
  if (r.grid) {
    nlohmann::json& g = j["grid"];
    g["step_mm"] = Num(r.grid->step_mm);
    g["what"] = "made lens - design lens (minus form), nodes row by row from +y, x from -x";
    g["nodes"] = r.grid->xy_mm.size();
    g["known"] = r.grid->known;
    g["max_abs_sphere_error_dpt"] = Num(r.grid->max_abs_sphere_error_dpt);
    g["max_abs_cylinder_error_dpt"] = Num(r.grid->max_abs_cylinder_error_dpt);
    // Against the DRP's tolerances: figures, not verdicts (LensPowerGrid).
    g["sphere_limit_dpt"] = Num(r.grid->sphere_limit_dpt);
    g["cylinder_limit_dpt"] = Num(r.grid->cylinder_limit_dpt);
    g["max_abs_sphere_error_over_limit"] =
        Num(r.grid->max_abs_sphere_error_dpt / r.grid->sphere_limit_dpt);
    g["max_abs_cylinder_error_over_limit"] =
        Num(r.grid->max_abs_cylinder_error_dpt / r.grid->cylinder_limit_dpt);
    g["nodes_over_sphere_limit"] = r.grid->nodes_over_sphere_limit;
    g["nodes_over_cylinder_limit"] = r.grid->nodes_over_cylinder_limit;
    auto column = [](const std::vector<double>& v, double scale) {
      nlohmann::json a = nlohmann::json::array();
      for (double x : v) a.push_back(std::isfinite(x) ? nlohmann::json(std::round(x * scale) / scale)
                                                      : nlohmann::json());
      return a;
    };
    std::vector<double> x, y;
    for (const Vec2& p : r.grid->xy_mm) x.push_back(p.x()), y.push_back(p.y());
    g["x_mm"] = column(x, 1000);
    g["y_mm"] = column(y, 1000);
    g["design_sphere_dpt"] = column(r.grid->design_sphere_dpt, 1e4);
    g["design_cylinder_dpt"] = column(r.grid->design_cylinder_dpt, 1e4);
    g["sphere_error_dpt"] = column(r.grid->sphere_error_dpt, 1e4);
    g["cylinder_error_dpt"] = column(r.grid->cylinder_error_dpt, 1e4);
  }
  return j;
}

namespace {

// A figure with its criterion's limit, U and verdict where one of that name exists.
reports::JudgedFigure JudgedIn(const LensPowerResult& r, const std::string& name, double value) {
  reports::JudgedFigure f;
  f.value = value;
  for (const auto* list : {&r.criteria, &r.design_criteria})
    for (const Criterion& c : *list)
      if (c.name == name) f.limit = c.limit, f.uncertainty = c.uncertainty, f.verdict = c.verdict;
  return f;
}

reports::ReferenceTable LensPowerTableOf(const LensPowerResult& r) {
  reports::ReferenceTable t;
  t.title = "Lens power (back vertex, both surfaces): design lens vs made lens";
  for (const LensPointReading& p : r.points) {
    // The S columns hold the minus-form sphere; errors against --rx where it was given.
    const std::string at = "lens." + p.name + ".";
    const std::optional<PowerComparison>& rx = p.made_vs_rx;
    const reports::ReferenceTableRow row{
        .name = p.name,
        .xy_mm = p.xy_mm,
        .design_mean_sphere_dpt = p.design.sphere_dpt,
        .measured_mean_sphere_dpt = p.made.sphere_dpt,
        .mean_sphere_error_dpt =
            JudgedIn(r, at + "sphere_error_dpt", rx ? rx->meridian_error_dpt : kNaN),
        .design_cylinder_dpt = p.design.cylinder_dpt,
        .measured_cylinder_dpt = p.made.cylinder_dpt,
        .cylinder_error_dpt =
            JudgedIn(r, at + "cylinder_error_dpt", rx ? std::abs(rx->cylinder_error_dpt) : kNaN),
        .axis_deg = p.made.axis_deg,
        .axis_error_deg = JudgedIn(r, at + "axis_error_deg", rx ? rx->axis_error_deg : kNaN),
        .count = 0};
    t.rows.push_back(row);
  }
  if (std::isfinite(r.addition_error_dpt))
    t.extra.emplace_back("Addition error", JudgedIn(r, "lens.addition_error_dpt", r.addition_error_dpt));
  if (r.prp_prism)
    t.extra.emplace_back(Str("Prism at the PRP (base ", Fixed(r.prp_prism->base_deg, 0), " deg)"),
                         JudgedIn(r, "lens.PRP.prism_dpt", r.prp_prism->prism_dpt));
  const std::optional<Prescription>& judged = r.rx_compensated ? r.rx_compensated : r.rx;
  t.notes.push_back(Str(r.rx_compensated ? "Compensated Rx " : "Rx ",
                        judged ? FormatPrescription(*judged) : std::string("none"),
                        "; errors against it (dS: the meridian error), minus form, TABO axes; "
                        "other surface ", r.other_source, "."));
  t.notes.push_back(Str("Thickness at the PRP ", Fixed(r.thickness_mm, 3), " mm (",
                        r.thickness_source, ", u ", Fixed(r.thickness_u_mm, 3), " mm), n ",
                        r.refractive_index, " (u ", r.refractive_index_u, ")",
                        r.design_gives_rx ? "." : "; the design does not give the prescription."));
  if (!r.made_pose_known)
    t.notes.push_back("No fixture: the best fit hides a prism or an axis made into the lens.");
  return t;
}

}  // namespace

void AddLensPowerPanels(const LensPowerResult& r, reports::Page& page) {
  // Across the page at the body text's size, as the surface's reference table (issue 33.5).
  const reports::Image table =
      reports::RenderReferenceTable(LensPowerTableOf(r), page.columns * page.panel_px - 8);
  page.panels.push_back(reports::ImagePanel{"lens power (both surfaces)", table.width,
                                            table.height, table.rgb, table.text, page.columns});
  if (!r.grid || !r.grid->known) return;
  reports::LensPowerMaps maps;
  maps.title = Str("made lens - design lens (max |dS| ", Fixed(r.grid->max_abs_sphere_error_dpt, 3),
                   " D, |dC| ", Fixed(r.grid->max_abs_cylinder_error_dpt, 3), " D)");
  maps.step_mm = r.grid->step_mm;
  maps.xy_mm = r.grid->xy_mm;
  maps.sphere_error_dpt = r.grid->sphere_error_dpt;
  maps.cylinder_error_dpt = r.grid->cylinder_error_dpt;
  for (const LensPointReading& p : r.points) maps.marks.push_back({p.name, p.xy_mm, 0, 0});
  for (const Criterion& c : r.criteria) {
    if (c.name == "lens.DRP.sphere_error_dpt") maps.limit_sphere_dpt = c.limit;
    if (c.name == "lens.DRP.cylinder_error_dpt") maps.limit_cylinder_dpt = c.limit;
  }
  const int span = std::min(2, page.columns);  // two maps side by side over two cells
  const reports::Image image = reports::RenderLensPowerMaps(maps, span * page.panel_px - 8);
  page.panels.push_back(reports::ImagePanel{"lens power error maps", image.width, image.height,
                                            image.rgb, image.text, span});
}

}  // namespace lensqc::qc
