// The LENS's power as a focimeter and ISO 21987 / ANSI Z80.1 see it (issue 29): back vertex power
// (sphere, cylinder, axis), addition and prism from both surfaces, against the prescription, with
// the standards' tolerances chosen by the prescription's power. The surface-only model of
// reference_points.h judges (n - 1) * curvature of one surface; this module builds the lens.
//
// Conventions (docs/lens-power.md):
// - Lens frame: x, y in the lens's plane, z the optical axis pointing OUT OF THE FRONT surface
//   (towards the object and the examiner), lengths in mm. It is the design frame of a front surface
//   measured from +z (core/exact_surface.h). Light travels front to back, along -z.
// - Curvature matrices K (2x2, symmetric, 1/m) are given in the lens's xy with the sign of
//   exact_surface.h for a surface seen from +z (the front side): positive where the surface is
//   convex seen from +z. A plus front surface and the usual concave back (seen from the eye) both
//   have K > 0 in this convention.
// - A back surface measured from ITS OWN side (the eye side up, as a machine measures a back) has
//   its own frame: the lens frame turned over about its y axis (x_own = -x, y_own = y,
//   z_own = -z), and its own curvature sign (convex seen from the eye positive). In xy that is a
//   mirror in x: BackPowerMatrixFromOwnSide and MirrorAxisDeg carry it into the lens frame.
// - Powers are dioptric power matrices F (2x2, D): F_xx the power in the x meridian, converging
//   positive. Axes are TABO degrees in [0, 180): counter-clockwise from +x seen from +z, i.e. the
//   lens seen from its front, as a prescription writes it.
// - The focimeter's convention: the back surface on the stop, the beam along the back surface's
//   normal there; back vertex power is the vergence leaving the back surface for a collimated beam
//   entering the front.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/geometry.h"
#include "core/power.h"
#include "core/rigid3.h"
#include "qc/lens/criteria.h"
#include "qc/lens/standards.h"

namespace lensqc::qc {

using Mat2 = Eigen::Matrix2d;

// ---------------------------------------------------------------------------------------------
// Surfaces' power matrices

// The curvature matrix (1/m) in the lens's xy of a surface's curvature at one point (1/mm, sign as
// exact_surface.h, principal directions in the frame the curvature was evaluated in): the principal
// directions projected onto xy. Exact where the normal is +z (an apex); a sloped point's tangent
// plane is foreshortened by the projection (use TangentCurvatureMatrixPerM there).
Mat2 CurvatureMatrixPerM(const SurfaceCurvature& c);

// The curvature matrix (1/m) of a toric: curvature `along_per_m` in the meridian at `along_deg`
// (TABO) and `across_per_m` in the meridian at right angles.
Mat2 ToricCurvatureMatrixPerM(double along_per_m, double across_per_m, double along_deg);

// F1 = (n - 1) K of a front surface (air to glass), K in the lens convention (convex seen from +z
// positive). Throws InvalidInputError for n outside (1, 3).
Mat2 FrontPowerMatrix(const Mat2& k_front_per_m, double refractive_index);
// F2 = (1 - n) K of a back surface (glass to air), K in the SAME convention as the front's (seen
// from +z, through the glass): a concave back (seen from the eye) has K > 0 and a minus power.
Mat2 BackPowerMatrix(const Mat2& k_back_per_m, double refractive_index);
// How a back surface's own frame (measured from its own +z, the eye side) lies on the lens frame.
enum class BackOwnFrame {
  // A physical turn-over about y: x_own = -x, y_own = y, z_own = -z (a machine's right-handed
  // frame with the lens on its front): xy mirrored in x, axes a -> 180 - a.
  kTurnedOverAboutY,
  // z mirrored, x and y kept (nurbs::SampleSide::kBack's convention, a design exported with the
  // lens's x and y; a left-handed view of the lens): no mirror in xy.
  kMirroredInZ,
};
// F2 of a back surface whose curvature was given in its own frame with its own sign (convex seen
// from the eye positive; a back concave seen from the eye has K_own < 0):
// F2 = (n - 1) MirrorX(K_own) turned over, (n - 1) K_own mirrored in z.
Mat2 BackPowerMatrixFromOwnSide(const Mat2& k_own_per_m,
                                double refractive_index,
                                BackOwnFrame frame);

// The mirror in x (x -> -x) of a matrix in xy: M m M with M = diag(-1, 1). Carries a back surface's
// own-frame matrix into the lens frame (and back: it is its own inverse).
Mat2 MirrorX(const Mat2& m);
// The same for an axis: a -> 180 - a, in [0, 180).
double MirrorAxisDeg(double axis_deg);

// ---------------------------------------------------------------------------------------------
// Back vertex power on axis (thin pencils, exact): Fv = F2 + (I - tau F1)^-1 F1, tau = t / n,
// t the centre thickness in m (the reduced thickness). Symmetrized against rounding. Throws
// InvalidInputError for a thickness that is not a finite number >= 0, n outside (1, 3), or
// tau F1 with an eigenvalue at 1 (the front's focus on the back: no finite vergence).
Mat2 BackVertexPower(const Mat2& f1_dpt,
                     const Mat2& f2_dpt,
                     double thickness_mm,
                     double refractive_index);
// The front vertex power (the lens reversed, light from back to front):
// F1 + (I - tau F2)^-1 F2. ISO 8598-1 reads a front-surface addition at the front vertex.
Mat2 FrontVertexPower(const Mat2& f1_dpt,
                      const Mat2& f2_dpt,
                      double thickness_mm,
                      double refractive_index);

// ---------------------------------------------------------------------------------------------
// Sphero-cylinders

enum class CylinderForm { kMinus, kPlus };

// A sphero-cylinder as a prescription writes it: the power in the axis meridian is the sphere,
// the power at right angles sphere + cylinder. axis_deg TABO [0, 180), 0 when the cylinder is 0.
struct SphereCylinder {
  double sphere_dpt = 0;
  double cylinder_dpt = 0;
  double axis_deg = 0;
};

// From a symmetric power matrix: minus form (sphere the more plus principal power, cylinder <= 0,
// axis along the sphere's meridian) or plus form (sphere the less plus, cylinder >= 0). The axis
// is 0 when |cylinder| < 1e-9 D.
SphereCylinder ToSphereCylinder(const Mat2& f_dpt, CylinderForm form);
// The power matrix of a sphero-cylinder in either form: S I + C n n^T, n at right angles to the
// axis.
Mat2 PowerMatrixOf(const SphereCylinder& sc);
// The other form of the same lens: sphere + cylinder, -cylinder, axis +- 90 (into [0, 180)).
SphereCylinder Transpose(const SphereCylinder& sc);
// The form of `sc` (a zero cylinder is both; reported as `form`), transposed where needed.
SphereCylinder InForm(const SphereCylinder& sc, CylinderForm form);
// Thibos power vector (core/power.h) of a power matrix: M = (F_xx + F_yy)/2, J0 = (F_xx - F_yy)/2,
// J45 = F_xy.
PowerVector PowerVectorOf(const Mat2& f_dpt);
// Its inverse: the power matrix [[M + J0, J45], [J45, M - J0]] of a power vector.
Mat2 MatrixOfPowerVector(const PowerVector& v);

// ---------------------------------------------------------------------------------------------
// Prescription

struct Prescription {
  SphereCylinder distance;             // as read (either form)
  std::optional<double> addition_dpt;  // ADD, when given
};

// Reads "SPH CYL AX [ADD]" (whitespace separated; the axis may be written "x90", "x 90" or
// "90"), cylinder in minus or plus form. Range: sphere +-30 D, cylinder +-15 D, axis 0..180 (180
// is 0), addition 0..5 D. Throws InvalidInputError with one line naming --rx for text that is not
// that or a value out of range.
Prescription ParsePrescription(const std::string& text);
// The canonical text: minus-cylinder form, "SPH CYL AX [ADD]" with signed powers to 0.01 D and
// the axis to whole degrees where it is whole ("-2.00 -0.75 90 +2.00"); ParsePrescription reads it
// back.
std::string FormatPrescription(const Prescription& rx, CylinderForm form = CylinderForm::kMinus);

// Measured against prescribed, both read in minus-cylinder form.
struct PowerComparison {
  SphereCylinder measured, prescribed;  // minus form
  double sphere_error_dpt = 0;          // measured - prescribed sphere
  double cylinder_error_dpt = 0;        // measured - prescribed cylinder (minus form)
  // The larger |error| of the two principal meridians' powers (sphere, sphere + cylinder): the
  // quantity the standards' "meridian power" tolerance applies to.
  double meridian_error_dpt = 0;
  // measured - prescribed axis, wrapped to (-90, 90]; NaN where either cylinder is below 1e-9 D
  // (an axis that does not exist).
  double axis_error_deg = 0;
  PowerError vector_error;  // measured - prescribed as power vectors (core/power.h)
};
PowerComparison ComparePower(const Mat2& measured_dpt, const SphereCylinder& prescribed);

// ---------------------------------------------------------------------------------------------
// Prism

// A lens's prism at a point: 100 tan(deviation) prism dioptres, the base direction (where the
// deviated light goes, towards the thicker part) in TABO degrees seen from the front.
struct Prism {
  double prism_dpt = 0;
  double base_deg = 0;      // [0, 360): 90 base up, 270 base down; 0 when prism_dpt < 1e-12
  Vec2 Components() const;  // (horizontal, vertical) prism dioptres, +x and +y positive
};

// Snell's law in vector form: the refracted unit direction of unit `direction` through a surface
// of unit `normal` (either orientation) from index n_from into n_to. Throws SolverError at total
// internal reflection.
Vec3 Refract(const Vec3& direction, const Vec3& normal, double n_from, double n_to);

// The prism from the surfaces' unit normals (lens frame, either orientation): the focimeter's ray
// leaves the back along `back_normal`; traced backwards it crosses the back undeviated and leaves
// the front refracted by `front_normal` (the front's normal where that ray meets it). A
// plano-parallel plate, tilted or not, gives exactly 0; a wedge of angle a about
// asin(n sin a) - a ~ (n - 1) a radians.
Prism PrismFromNormals(const Vec3& front_normal, const Vec3& back_normal, double refractive_index);

// The prism split as a prescription writes it for eye 'R' or 'L' (seen from the front the right
// eye's nose is at +x, the left eye's at -x): horizontal "in" (base nasal) or "out", vertical "up"
// or "down". Throws InvalidInputError for another eye.
struct PrismParts {
  double horizontal_dpt = 0;    // >= 0
  std::string horizontal_base;  // "in", "out" or "" when 0
  double vertical_dpt = 0;      // >= 0
  std::string vertical_base;    // "up", "down" or "" when 0
};
PrismParts SplitPrism(const Prism& p, char eye);

// Prentice's rule for a thin lens: the prism at `decentration_mm` from the optical centre of a
// lens of power `power_dpt` (the gradient of the ray deviation: P = -F d, cm x D); for testing
// and for the prism a decentration makes.
Prism PrenticePrism(const Mat2& power_dpt, const Vec2& decentration_mm);

// ---------------------------------------------------------------------------------------------
// Off axis: two analytic surfaces, the narrow pencil and the real-ray trace

// A surface as the tracer needs it: z = Sag(x, y) in its own frame (mm), +z its lens-convention
// side (the front's side), with the analytic gradient. Implementations are immutable.
class SagSurface {
 public:
  virtual ~SagSurface() = default;
  virtual double Sag(const Vec2& xy_mm) const = 0;
  virtual Vec2 Gradient(const Vec2& xy_mm) const = 0;
  // Hessian of the sag (1/mm); default: central differences of Gradient (about 1e-9 relative).
  virtual Mat2 Hessian(const Vec2& xy_mm) const;
};

// z = -(cx x^2 + cy y^2) / (1 + sqrt(1 - cx^2 x^2 - cy^2 y^2)): a biconic without conic terms,
// apex curvatures cx, cy (1/mm, convex seen from +z positive) along its own x and y; cx == cy is a
// sphere. Throws InvalidInputError where the root is not real.
class BiconicSurface final : public SagSurface {
 public:
  BiconicSurface(double cx_per_mm, double cy_per_mm);
  double Sag(const Vec2& xy_mm) const override;
  Vec2 Gradient(const Vec2& xy_mm) const override;

 private:
  double cx_, cy_;
};

// A sag surface placed in the lens frame: x_lens = lens_from_own * x_own (turns, tilts, shifts).
struct PlacedSurface {
  const SagSurface* shape = nullptr;
  Rigid3d lens_from_own;
};

// A point on a placed surface in the lens convention whatever the placement (a back placed
// turned over from its own frame included): position (lens frame, mm), unit normal with n.z > 0,
// and its curvature matrix (1/mm, convex seen from +z positive) in the orthonormal tangent basis
// (t1, t2): t1 the projection of lens x on the tangent plane, t2 = normal x t1.
struct SurfaceSample {
  Vec3 position_mm = Vec3::Zero();
  Vec3 normal = Vec3::UnitZ();
  Vec3 t1 = Vec3::UnitX(), t2 = Vec3::UnitY();
  Mat2 curvature_per_mm = Mat2::Zero();
};

// Where the line origin + s direction meets the surface: Newton on s from where the line crosses
// the own frame's z = 0 plane (the apex plane), to 1e-13 mm. Throws SolverError when it does not
// converge in 50 steps.
Vec3 Intersect(const PlacedSurface& s, const Vec3& origin_mm, const Vec3& direction);
SurfaceSample SampleAt(const PlacedSurface& s, const Vec3& point_mm);
// The tangent-plane curvature matrix (1/m, lens convention) in (t1, t2) at a point: for a sloped
// point, what CurvatureMatrixPerM foreshortens.
Mat2 TangentCurvatureMatrixPerM(const PlacedSurface& s, const Vec3& point_mm);

// The back vertex power at a point off axis, the focimeter's way, by the generalized Coddington
// equations (Landgrave & Moya-Cessa, JOSA A 13:1637, 1996; Kneisly 1964): a collimated narrow
// pencil whose chief ray leaves the back along its normal at `back_at`, refracted at `front_at`
// (the front where that ray, traced backwards along the back's normal, meets it), carried along
// the chief ray in the glass, refracted at the back. Only the two samples enter (positions,
// normals, tangent-plane curvatures in the lens convention), so any pair of surfaces (analytic or
// ExactSurface) can be read this way. D, in (t1, t2) of `back_at`; at an apex pair on one axis it
// is BackVertexPower. Throws SolverError at total internal reflection or a focus inside the glass.
Mat2 PencilBackVertexPower(const SurfaceSample& front_at,
                           const SurfaceSample& back_at,
                           double refractive_index);

// The lens at one point of its back, the focimeter's way (file comment): the chief ray along the
// back's normal at the back point above `back_xy_mm`.
struct LensPointPower {
  Vec3 back_point_mm = Vec3::Zero(), front_point_mm = Vec3::Zero();
  double thickness_mm = 0;  // along the chief ray in the glass
  Prism prism;
  // The on-axis formula read at the point: the tangent-plane curvatures of both surfaces where
  // the chief ray crosses them, the local thickness along it. An estimate only: it misses the
  // obliquity at the front (0.002 to 0.017 D at 2 mm from the centre, 0.05 to 0.43 D at 10 mm on
  // the test's lenses, docs/lens-power.md); pencil_dpt is the power. In (t1, t2) of the back
  // point, D.
  Mat2 local_formula_dpt = Mat2::Zero();
  // The narrow pencil traced through both surfaces (generalized Coddington, PencilBackVertexPower):
  // the exact second-order vergence of the chief ray's neighbourhood. In the same basis, D.
  Mat2 pencil_dpt = Mat2::Zero();
  // The real-ray vergence: a collimated bundle of real rays (+-h about the chief ray)
  // traced with Snell's law through both surfaces, their slopes against their positions on the
  // plane normal to the chief ray at the back point; D, in the same basis. NaN matrix when the
  // trace was not asked for.
  Mat2 traced_dpt = Mat2::Constant(std::numeric_limits<double>::quiet_NaN());
  double traced_asymmetry_dpt = 0;  // |antisymmetric part| of the traced matrix (a check)
};
// Throws SolverError where a ray misses a surface or is reflected internally.
LensPointPower PowerThroughLens(const PlacedSurface& front,
                                const PlacedSurface& back,
                                const Vec2& back_xy_mm,
                                double refractive_index,
                                bool trace = true,
                                double bundle_half_width_mm = 0.02);

// ---------------------------------------------------------------------------------------------
// The same from ExactSurfaces (the check's designs and made surfaces)

// How a surface's own (design or measurement) frame lies on the lens frame:
//   x_lens = lens_from_surface * (M x_surface), M = diag(1, 1, -1) when mirrored_in_z, else I.
// A front in the lens's design frame: identity. A back design in nurbs::SampleSide::kBack's
// convention (the lens on its front, measured from +z, x and y kept, z mirrored: a left-handed
// view of the lens frame): mirrored_in_z with the back's apex at z = -t; its axes need no mirror.
// A back whose frame is a physical turn-over of the lens (x_own = -x, y_own = y, z_own = -z, as a
// machine's right-handed frame with the lens on its front): a rotation by 180 deg about y in
// lens_from_surface, which mirrors its axes in x (MirrorAxisDeg).
struct SurfaceFrame {
  Rigid3d lens_from_surface;
  bool mirrored_in_z = false;
};

// The sample (lens convention, SurfaceSample) of `surface` at `uv`.
SurfaceSample SampleOf(const ExactSurface& surface, const Vec2& uv, const SurfaceFrame& frame);

// Where the line origin + s direction (lens frame) meets `surface`: Newton on s with the foot
// point's signed distance and normal (ExactSurface::Project), to 1e-9 mm. Throws SolverError when
// it does not converge in 50 steps or the line runs along the surface.
struct SurfaceHit {
  Vec2 uv = Vec2::Zero();
  Vec3 position_mm = Vec3::Zero();  // lens frame
};
SurfaceHit IntersectSurface(const ExactSurface& surface,
                            const SurfaceFrame& frame,
                            const Vec3& origin_mm,
                            const Vec3& direction,
                            const Vec2* seed_uv = nullptr);

// The focimeter's reading at the back point above `back_xy_mm` (lens frame) of the lens made of
// two ExactSurfaces: the chief ray along the back's normal, the front where it meets it, the
// prism, the local thickness along the ray, and the back vertex power of the narrow pencil
// (PencilBackVertexPower, D, in the back sample's (t1, t2)).
struct ExactLensPoint {
  SurfaceSample front, back;
  Vec2 front_uv = Vec2::Zero(), back_uv = Vec2::Zero();
  double thickness_mm = 0;
  Prism prism;
  Mat2 power_dpt = Mat2::Zero();
};
ExactLensPoint PowerThroughLens(const ExactSurface& front,
                                const SurfaceFrame& front_frame,
                                const ExactSurface& back,
                                const SurfaceFrame& back_frame,
                                const Vec2& back_xy_mm,
                                double refractive_index);

// ---------------------------------------------------------------------------------------------
// Tolerances by the prescription's power (standards.h)

struct LensPowerUncertainty {  // standard uncertainties (k = 1); the guard band is U = 2 u
  double sphere_dpt = 0;
  double cylinder_dpt = 0;
  double axis_deg = 0;
  double addition_dpt = 0;
  double prism_dpt = 0;
};

// How the back vertex power moves with the thickness and the index, the surfaces' curvatures held
// (K in the lens convention, 1/m): central differences of BackVertexPower (steps 1e-3 mm and
// 1e-5; exact to about 1e-9 D per mm and per unit index). For spheres dFv/dt is
// F1^2 / (n (1 - tau F1)^2) per m and dFv/dn = (K1 - F1^2 t / n^2) / (1 - tau F1)^2 - K2.
struct BackVertexSensitivity {
  Mat2 per_mm = Mat2::Zero();     // dFv / dt, D per mm
  Mat2 per_index = Mat2::Zero();  // dFv / dn, D per unit of index
};
BackVertexSensitivity BackVertexSensitivities(const Mat2& k_front_per_m,
                                              const Mat2& k_back_per_m,
                                              double thickness_mm,
                                              double refractive_index);

// Standard uncertainties (k = 1) of a power as a power vector, D.
struct PowerVectorUncertainty {
  double m_dpt = 0;
  double j0_dpt = 0;
  double j45_dpt = 0;
};

// The criteria's uncertainties of the lens power at a point from the measured surface's power-
// vector uncertainty as it enters Fv (one to one for a back surface: Fv is linear in F2; for a
// front, (I - tau F1)^-1 dF1 (I - tau F1)^-1, 1 + 2 tau F1 in each meridian), the thickness's and
// the index's (uncorrelated, summed in quadrature through `sensitivity`):
//   u_M, u_J0, u_J45 each the root sum of squares of its three parts;
//   sphere (a principal meridian, M +- the J along the cylinder) sqrt(u_M^2 + max(u_J0, u_J45)^2);
//   cylinder 2 max(u_J0, u_J45); axis max(u_J0, u_J45) / |C_rx| in degrees (infinite without a
//   prescribed cylinder, where no axis is judged). addition_dpt and prism_dpt are left 0: they
//   come from two points and from the normals, for the caller to give.
LensPowerUncertainty LensPowerUncertaintyOf(const PowerVectorUncertainty& surface,
                                            const BackVertexSensitivity& sensitivity,
                                            double u_thickness_mm,
                                            double u_index,
                                            double rx_cylinder_dpt);

struct LensPowerJudgeInput {
  Prescription rx;
  Standard standard = Standard::kAnsiZ80_1_2015;
  LensType lens_type = LensType::kSingleVision;
  // The made lens's back vertex power at the DRP (distance) and NRP (near); the addition is the
  // mean-sphere difference NRP - DRP.
  std::optional<Mat2> drp_power_dpt, nrp_power_dpt;
  std::optional<Prism> prp_prism;  // the made lens's prism at the PRP
  Prism rx_prism;                  // the prescribed prism (0 without)
  LensPowerUncertainty u;
};

// ANSI Z80.1-2015's prism tolerance at the PRP: 0.33 prism dioptres, or the PRP within 1.0 mm of
// its place (LENS-STANDARDS); ISO 21987's prism table is not in lensqc's tables (standards.h), so
// under ISO the prism is not judged (a criterion with a note).
inline constexpr double kAnsiPrismToleranceDpt = 0.33;
// That tolerance for a prism error `error_dpt` (horizontal, vertical components) on a lens of the
// prescription's power matrix F: the larger of 0.33 and the prism a 1.0 mm decentration gives in
// the error's direction (Prentice, 0.1 cm / |F^-1 e|, e the error's unit direction): 0.33 up to
// 3.30 D, 0.1 |F| prism dioptres above for a sphere; 0.33 where F has no power along e.
double AnsiPrismToleranceDpt(const Mat2& rx_power_dpt, const Vec2& error_dpt);

// The criteria (criteria.h, ISO 14253-1 decision rule, U = 2 u):
// - "DRP.sphere_error_dpt": |meridian error| against the sphere table by the larger |principal
//   meridian power| of the prescription;
// - "DRP.cylinder_error_dpt": |cylinder error| against CylinderTolerance(row of that meridian,
//   |rx cylinder|);
// - "DRP.axis_error_deg": |axis error| against the axis table by |rx cylinder|, only where the
//   table has a tolerance for it (no axis below 0.12 D);
// - "addition_error_dpt" with an addition in the prescription and both DRP and NRP powers (a
//   prescribed addition without an NRP power is an unjudged criterion with a note);
// - "PRP.prism_dpt": |measured - prescribed prism| as vectors, with a PRP prism, against
//   AnsiPrismToleranceDpt by the prescription's power (ANSI; unjudged with a note under ISO).
// Throws InvalidInputError without a DRP power.
std::vector<Criterion> LensPowerCriteria(const LensPowerJudgeInput& in);

}  // namespace lensqc::qc
