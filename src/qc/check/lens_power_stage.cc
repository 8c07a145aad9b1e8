#include "qc/check/lens_power_stage.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "core/errors.h"
#include "core/log.h"
#include "nurbs/sample_designs.h"
#include "qc/lens/json_io.h"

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

// Where the back sits: mirrored in z (its design frame is make-sample --side back's), shifted
// along z so that the lens is `thickness_mm` thick along z at the PRP.
SurfaceFrame BackFrame(const ExactSurface& front, const ExactSurface& back, const Vec2& prp_mm,
                       double thickness_mm) {
  const Vec3 above(prp_mm.x(), prp_mm.y(), 100.0);
  const double front_z =
      IntersectSurface(front, SurfaceFrame{}, above, -Vec3::UnitZ()).position_mm.z();
  SurfaceFrame frame;
  frame.mirrored_in_z = true;
  const double back_z = IntersectSurface(back, frame, above, -Vec3::UnitZ()).position_mm.z();
  frame.lens_from_surface.translation = Vec3(0, 0, front_z - thickness_mm - back_z);
  return frame;
}

// The prescription at a point: the distance power, at the NRP with the addition on the sphere.
SphereCylinder RxAt(const Prescription& rx, const std::string& point) {
  SphereCylinder sc = rx.distance;
  if (point == "NRP" && rx.addition_dpt) sc.sphere_dpt += *rx.addition_dpt;
  return sc;
}

// The reading at one reference point; `error` the made back's surface power error there.
LensPointReading ReadPoint(const std::string& name, const Vec2& xy, const ExactSurface& front,
                           const ExactSurface& back, const SurfaceFrame& back_frame,
                           const PointPower* error, const LensPowerInput& in) {
  const ExactLensPoint p = PowerThroughLens(front, SurfaceFrame{}, back, back_frame, xy,
                                            in.refractive_index);
  LensPointReading out;
  out.name = name;
  out.xy_mm = xy;
  out.design_dpt = p.power_dpt;
  out.design = ToSphereCylinder(out.design_dpt, CylinderForm::kMinus);
  out.prism = p.prism;
  out.thickness_mm = p.thickness_mm;
  out.made_known = error && error->fitted;
  // Fv is linear in F2, and the back's F2 is its own-side surface power as it is (header).
  out.made_dpt = out.made_known ? Mat2(out.design_dpt + MatrixOfPowerVector(error->error.delta))
                                : Mat2::Constant(kNaN);
  out.made = out.made_known ? ToSphereCylinder(out.made_dpt, CylinderForm::kMinus)
                            : SphereCylinder{kNaN, kNaN, kNaN};
  if (in.rx) {
    out.design_vs_rx = ComparePower(out.design_dpt, RxAt(*in.rx, name));
    if (out.made_known) out.made_vs_rx = ComparePower(out.made_dpt, RxAt(*in.rx, name));
  }
  if (out.made_known) {
    const Mat2 k1 = 1000.0 / in.front_radius_mm * Mat2::Identity();
    const Mat2 k2 = MatrixOfPowerVector(error->design_vector) / (1.0 - in.refractive_index);
    const PowerVectorUncertainty u_surface{error->u_mean_sphere_dpt, error->u_j0_dpt,
                                           error->u_j45_dpt};
    out.u = LensPowerUncertaintyOf(
        u_surface, BackVertexSensitivities(k1, k2, in.thickness_mm, in.refractive_index), 0.0, 0.0,
        in.rx ? in.rx->distance.cylinder_dpt : 0.0);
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
  LensPowerJudgeInput design;
  design.rx = *in.rx;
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
    r.notes.push_back(Str("the design does not give the prescription ", FormatPrescription(*in.rx),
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
  j["prism_dpt"] = Num(p.prism.prism_dpt);
  j["prism_base_deg"] = Num(p.prism.base_deg);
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

LensPowerResult ComputeLensPower(const LensPowerInput& in) {
  if (!in.back || !in.reference_power)
    throw InvalidInputError("lens power: no design surface or reference-point power");
  if (!ErrorAt(*in.reference_power, "DRP"))
    throw InvalidInputError(
        "--front-radius-mm needs --reference-points with a DRP (the lens's power is read there)");
  if (!(in.thickness_mm > 0))
    throw InvalidInputError(Str("--centre-thickness-mm must be > 0 mm, got ", in.thickness_mm));
  const std::shared_ptr<const ExactSurface> front = FrontSphere(in.front_radius_mm);
  // The thickness is the gauge's at the PRP: the reference points' PRP where given, else --prp.
  const PointPower* prp_point = ErrorAt(*in.reference_power, "PRP");
  const Vec2 thickness_at_mm = prp_point ? prp_point->xy_mm : in.prp_mm;
  const SurfaceFrame back_frame = BackFrame(*front, *in.back, thickness_at_mm, in.thickness_mm);
  LensPowerResult r;
  r.front_radius_mm = in.front_radius_mm;
  r.thickness_mm = in.thickness_mm;
  r.thickness_source = "--centre-thickness-mm";
  r.refractive_index = in.refractive_index;
  r.rx = in.rx;
  r.convention =
      "back vertex power of a narrow pencil, the focimeter's way (the back on the stop, the beam "
      "along the back's normal); sphere, cylinder (minus form), axis TABO seen from the front; the "
      "design face is the back in make-sample --side back's frame (mirrored in z, x and y the "
      "lens's); made = design + the back's fitted surface power error";
  for (const std::string name : {"DRP", "NRP", "PRP"}) {
    const PointPower* error = ErrorAt(*in.reference_power, name);
    if (error)
      r.points.push_back(ReadPoint(name, error->xy_mm, *front, *in.back, back_frame, error, in));
  }
  const LensPointReading* drp = r.Find("DRP");
  const LensPointReading* nrp = r.Find("NRP");
  const LensPointReading* prp = r.Find("PRP");
  r.prp_prism = (prp ? prp : drp)->prism;
  auto mean_dpt = [](const Mat2& f) { return PowerVectorOf(f).m_dpt; };
  if (nrp) {
    r.design_addition_dpt = mean_dpt(nrp->design_dpt) - mean_dpt(drp->design_dpt);
    if (nrp->made_known && drp->made_known)
      r.made_addition_dpt = mean_dpt(nrp->made_dpt) - mean_dpt(drp->made_dpt);
  }
  if (in.rx && in.rx->addition_dpt)
    r.addition_error_dpt = r.made_addition_dpt - *in.rx->addition_dpt;
  // The judgement first, so that the design's finding is the first note: it says what the
  // making cannot repair.
  if (in.rx)
    Judge(in, r);
  else
    r.notes.push_back("no prescription was given (--rx): the lens's power is reported, not judged");
  if (!prp)
    r.notes.push_back("no PRP among the reference points: the prism is the DRP's");
  r.notes.push_back(
      "the made lens's prism is the design lens's: a tilt made into the back shows under a fixture "
      "as the placement's prism, not here");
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
  j["front_radius_mm"] = Num(r.front_radius_mm);
  j["thickness_mm"] = Num(r.thickness_mm);
  j["thickness_source"] = r.thickness_source;
  j["refractive_index"] = Num(r.refractive_index);
  j["prescription"] = r.rx ? nlohmann::json(FormatPrescription(*r.rx)) : nlohmann::json();
  j["design_gives_prescription"] = r.rx ? nlohmann::json(r.design_gives_rx) : nlohmann::json();
  j["convention"] = r.convention;
  j["notes"] = r.notes;
  return j;
}

}  // namespace lensqc::qc
