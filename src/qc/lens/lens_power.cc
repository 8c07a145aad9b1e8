#include "qc/lens/lens_power.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <sstream>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::qc {
namespace {

constexpr double kDegPerRad = 180.0 / M_PI;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// Below this a cylinder has no axis (power.h's threshold).
constexpr double kNoCylinderDpt = 1e-9;

double WrapAxisDeg(double deg) {
  deg = std::fmod(deg, 180.0);
  if (deg < 0) deg += 180.0;
  if (deg >= 180.0 - 1e-12) deg = 0.0;
  return deg;
}

Mat2 Symmetric(const Mat2& m) { return 0.5 * (m + m.transpose()); }

void ValidateThickness(double thickness_mm) {
  if (!(std::isfinite(thickness_mm) && thickness_mm >= 0))
    throw InvalidInputError(
        Str("lens thickness must be a finite number >= 0 mm, got ", thickness_mm));
}

// (I - tau F)^-1 F: the vergence a collimated beam has after surface F and the reduced distance
// tau (m) in the glass.
Mat2 TransferredPower(const Mat2& f_dpt, double thickness_mm, double n) {
  ValidateRefractiveIndex(n);
  ValidateThickness(thickness_mm);
  const double tau_m = thickness_mm * 1e-3 / n;
  const Mat2 a = Mat2::Identity() - tau_m * f_dpt;
  if (std::abs(a.determinant()) < 1e-12)
    throw InvalidInputError(
        Str("the front surface's focus lies on the back (tau F1 = 1 at thickness ", thickness_mm,
            " mm): no finite back vertex power"));
  return a.inverse() * f_dpt;
}

}  // namespace

// --- Surfaces' power matrices ---------------------------------------------------------------

Mat2 CurvatureMatrixPerM(const SurfaceCurvature& c) {
  Vec2 d1 = c.dir1.head<2>(), d2 = c.dir2.head<2>();
  if (c.umbilic || d1.norm() < 1e-12 || d2.norm() < 1e-12)
    return 1000.0 * c.mean * Mat2::Identity();
  d1.normalize();
  d2.normalize();
  return Symmetric(1000.0 * (c.k1 * d1 * d1.transpose() + c.k2 * d2 * d2.transpose()));
}

Mat2 ToricCurvatureMatrixPerM(double along_per_m, double across_per_m, double along_deg) {
  const double a = along_deg / kDegPerRad;
  const Vec2 along(std::cos(a), std::sin(a)), across(-std::sin(a), std::cos(a));
  return along_per_m * along * along.transpose() + across_per_m * across * across.transpose();
}

Mat2 FrontPowerMatrix(const Mat2& k_front_per_m, double refractive_index) {
  ValidateRefractiveIndex(refractive_index);
  return (refractive_index - 1.0) * Symmetric(k_front_per_m);
}

Mat2 BackPowerMatrix(const Mat2& k_back_per_m, double refractive_index) {
  ValidateRefractiveIndex(refractive_index);
  // Glass (n) to air (1). K > 0 is convex seen from +z: the centre of curvature lies on the -z
  // side, downstream of the surface for light travelling -z, so r = 1/K > 0 in the light's
  // direction and the power (n' - n) / r is (1 - n) K.
  return (1.0 - refractive_index) * Symmetric(k_back_per_m);
}

Mat2 BackPowerMatrixFromOwnSide(const Mat2& k_own_per_m,
                                double refractive_index,
                                BackOwnFrame frame) {
  // Either frame swaps the side the surface is seen from (convex from the eye is concave from the
  // front): K = -K_own; the turn-over also mirrors x.
  const Mat2 k_lens =
      frame == BackOwnFrame::kTurnedOverAboutY ? Mat2(-MirrorX(k_own_per_m)) : Mat2(-k_own_per_m);
  return BackPowerMatrix(k_lens, refractive_index);
}

Mat2 MirrorX(const Mat2& m) {
  Mat2 r = m;
  r(0, 1) = -m(0, 1);
  r(1, 0) = -m(1, 0);
  return r;
}

double MirrorAxisDeg(double axis_deg) { return WrapAxisDeg(180.0 - axis_deg); }

// --- Vertex powers --------------------------------------------------------------------------

Mat2 BackVertexPower(const Mat2& f1_dpt,
                     const Mat2& f2_dpt,
                     double thickness_mm,
                     double refractive_index) {
  return Symmetric(f2_dpt + TransferredPower(f1_dpt, thickness_mm, refractive_index));
}

Mat2 FrontVertexPower(const Mat2& f1_dpt,
                      const Mat2& f2_dpt,
                      double thickness_mm,
                      double refractive_index) {
  return Symmetric(f1_dpt + TransferredPower(f2_dpt, thickness_mm, refractive_index));
}

// --- Sphero-cylinders -----------------------------------------------------------------------

PowerVector PowerVectorOf(const Mat2& f) {
  return PowerVector{0.5 * (f(0, 0) + f(1, 1)), 0.5 * (f(0, 0) - f(1, 1)),
                     0.5 * (f(0, 1) + f(1, 0))};
}

Mat2 MatrixOfPowerVector(const PowerVector& v) {
  Mat2 m;
  m << v.m_dpt + v.j0_dpt, v.j45_dpt, v.j45_dpt, v.m_dpt - v.j0_dpt;
  return m;
}

SphereCylinder ToSphereCylinder(const Mat2& f_dpt, CylinderForm form) {
  // The plus form through core/power.h's inverse power vector, so that both modules agree on
  // the axis to the last bit.
  const SurfacePower p = FromPowerVector(PowerVectorOf(f_dpt));
  SphereCylinder plus{p.mean_sphere_dpt - 0.5 * p.cylinder_dpt, p.cylinder_dpt, p.axis_deg};
  if (plus.cylinder_dpt < kNoCylinderDpt) plus.cylinder_dpt = plus.axis_deg = 0;
  return form == CylinderForm::kPlus ? plus : Transpose(plus);
}

Mat2 PowerMatrixOf(const SphereCylinder& sc) {
  const double a = sc.axis_deg / kDegPerRad;
  const Vec2 across(-std::sin(a), std::cos(a));  // the cylinder's power meridian
  return sc.sphere_dpt * Mat2::Identity() + sc.cylinder_dpt * across * across.transpose();
}

SphereCylinder Transpose(const SphereCylinder& sc) {
  if (sc.cylinder_dpt == 0) return sc;
  return SphereCylinder{sc.sphere_dpt + sc.cylinder_dpt, -sc.cylinder_dpt,
                        WrapAxisDeg(sc.axis_deg + 90.0)};
}

SphereCylinder InForm(const SphereCylinder& sc, CylinderForm form) {
  const bool is_plus = sc.cylinder_dpt > 0, is_minus = sc.cylinder_dpt < 0;
  if ((form == CylinderForm::kMinus && is_plus) || (form == CylinderForm::kPlus && is_minus))
    return Transpose(sc);
  return sc;
}

// --- Prescription ---------------------------------------------------------------------------

namespace {

[[noreturn]] void BadRx(const std::string& text, const std::string& why) {
  throw InvalidInputError("--rx must be \"SPH CYL AX [ADD]\" (e.g. \"-2.00 -0.75 90 +2.00\"): " +
                          why + ", got '" + Excerpt(text) + "'");
}

// The text's tokens, an 'x' or 'X' (the axis marker) a token of its own wherever it stands.
std::vector<std::string> RxTokens(const std::string& text) {
  std::vector<std::string> tokens;
  std::string current;
  auto flush = [&] {
    if (!current.empty()) tokens.push_back(current);
    current.clear();
  };
  for (char ch : text) {
    if (std::isspace(static_cast<unsigned char>(ch))) {
      flush();
    } else if (ch == 'x' || ch == 'X') {
      flush();
      tokens.emplace_back("x");
    } else {
      current += ch;
    }
  }
  flush();
  return tokens;
}

double RxNumber(const std::string& token, const std::string& text, const char* what) {
  const char* begin = token.c_str();
  char* end = nullptr;
  const double v = std::strtod(begin, &end);
  if (end == begin || *end != '\0' || !std::isfinite(v))
    BadRx(text, Str(what, " '", Excerpt(token, 12), "' is not a number"));
  return v;
}

void RxRange(
    double v, double lo, double hi, const std::string& text, const char* what, const char* unit) {
  if (v < lo || v > hi) BadRx(text, Str(what, " ", v, " ", unit, " is outside ", lo, "..", hi));
}

std::string Signed(double v) {
  const double r = std::round(v * 100.0) / 100.0 + 0.0;  // no "-0.00"
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%+.2f", r);
  return buffer;
}

}  // namespace

Prescription ParsePrescription(const std::string& text) {
  std::vector<std::string> tokens = RxTokens(text);
  // The axis marker may only stand right before the axis (the third number).
  for (size_t i = 0; i < tokens.size(); ++i)
    if (tokens[i] == "x" && i != 2) BadRx(text, "'x' stands only before the axis");
  if (tokens.size() > 2 && tokens[2] == "x") tokens.erase(tokens.begin() + 2);
  if (tokens.size() != 3 && tokens.size() != 4) BadRx(text, Str(tokens.size(), " fields"));
  Prescription rx;
  rx.distance.sphere_dpt = RxNumber(tokens[0], text, "sphere");
  rx.distance.cylinder_dpt = RxNumber(tokens[1], text, "cylinder");
  rx.distance.axis_deg = RxNumber(tokens[2], text, "axis");
  RxRange(rx.distance.sphere_dpt, -30, 30, text, "sphere", "D");
  RxRange(rx.distance.cylinder_dpt, -15, 15, text, "cylinder", "D");
  RxRange(rx.distance.axis_deg, 0, 180, text, "axis", "deg");
  rx.distance.axis_deg = WrapAxisDeg(rx.distance.axis_deg);
  if (rx.distance.cylinder_dpt == 0) rx.distance.axis_deg = 0;  // no cylinder, no axis
  if (tokens.size() == 4) {
    rx.addition_dpt = RxNumber(tokens[3], text, "addition");
    RxRange(*rx.addition_dpt, 0, 5, text, "addition", "D");
  }
  return rx;
}

std::string FormatPrescription(const Prescription& rx, CylinderForm form) {
  const SphereCylinder sc = InForm(rx.distance, form);
  const double axis = sc.cylinder_dpt == 0 ? 0.0 : sc.axis_deg;
  char axis_text[32];
  if (std::abs(axis - std::round(axis)) < 1e-9)
    std::snprintf(axis_text, sizeof axis_text, "%.0f", WrapAxisDeg(std::round(axis)));
  else
    std::snprintf(axis_text, sizeof axis_text, "%.1f", axis);
  std::string out = Signed(sc.sphere_dpt) + " " + Signed(sc.cylinder_dpt) + " " + axis_text;
  if (rx.addition_dpt) out += " " + Signed(*rx.addition_dpt);
  return out;
}

PowerComparison ComparePower(const Mat2& measured_dpt, const SphereCylinder& prescribed) {
  PowerComparison c;
  c.measured = ToSphereCylinder(measured_dpt, CylinderForm::kMinus);
  c.prescribed = InForm(prescribed, CylinderForm::kMinus);
  c.sphere_error_dpt = c.measured.sphere_dpt - c.prescribed.sphere_dpt;
  c.cylinder_error_dpt = c.measured.cylinder_dpt - c.prescribed.cylinder_dpt;
  // The principal meridians matched by rank (the more plus with the more plus), as a focimeter
  // reading is compared with the prescription.
  const double second = (c.measured.sphere_dpt + c.measured.cylinder_dpt) -
                        (c.prescribed.sphere_dpt + c.prescribed.cylinder_dpt);
  c.meridian_error_dpt = std::max(std::abs(c.sphere_error_dpt), std::abs(second));
  c.axis_error_deg = std::abs(c.measured.cylinder_dpt) < kNoCylinderDpt ||
                             std::abs(c.prescribed.cylinder_dpt) < kNoCylinderDpt
                         ? kNaN
                         : AxisDifferenceDeg(c.measured.axis_deg, c.prescribed.axis_deg);
  c.vector_error =
      VectorDifference(PowerVectorOf(measured_dpt), PowerVectorOf(PowerMatrixOf(c.prescribed)));
  return c;
}

// --- Prism ----------------------------------------------------------------------------------

Vec2 Prism::Components() const {
  const double b = base_deg / kDegPerRad;
  return Vec2(prism_dpt * std::cos(b), prism_dpt * std::sin(b));
}

Vec3 Refract(const Vec3& direction, const Vec3& normal, double n_from, double n_to) {
  const Vec3 d = direction.normalized();
  Vec3 n = normal.normalized();
  if (n.dot(d) > 0) n = -n;  // against the ray
  const double cos_i = -n.dot(d);
  const double eta = n_from / n_to;
  const double k = 1.0 - eta * eta * (1.0 - cos_i * cos_i);
  if (k < 0) throw SolverError("ray reflected totally inside the lens");
  return (eta * d + (eta * cos_i - std::sqrt(k)) * n).normalized();
}

namespace {

// The prism between the focimeter's ray leaving the back (traced backwards: `reversed_in`,
// towards the front) and the same ray before the front (`reversed_out`, traced backwards). The
// light really travels -reversed_out -> -reversed_in; a prism deviates it towards its base, so
// the base lies along (-reversed_in) - (-reversed_out).
Prism PrismOfDirections(const Vec3& reversed_in, const Vec3& reversed_out) {
  Prism p;
  const double delta =
      std::atan2(reversed_in.cross(reversed_out).norm(), reversed_in.dot(reversed_out));
  p.prism_dpt = 100.0 * std::tan(delta);
  const Vec3 base = reversed_out - reversed_in;
  if (p.prism_dpt >= 1e-12) {
    double deg = std::atan2(base.y(), base.x()) * kDegPerRad;
    if (deg < 0) deg += 360.0;
    p.base_deg = deg >= 360.0 - 1e-12 ? 0.0 : deg;
  }
  return p;
}

Vec3 TowardsFront(const Vec3& v) {
  const Vec3 u = v.normalized();
  return u.z() < 0 ? Vec3(-u) : u;
}

}  // namespace

Prism PrismFromNormals(const Vec3& front_normal, const Vec3& back_normal, double refractive_index) {
  ValidateRefractiveIndex(refractive_index);
  const Vec3 u0 = TowardsFront(back_normal);
  const Vec3 u1 = Refract(u0, back_normal, 1.0, refractive_index);  // = u0: normal incidence
  const Vec3 u2 = Refract(u1, front_normal, refractive_index, 1.0);
  return PrismOfDirections(u0, u2);
}

PrismParts SplitPrism(const Prism& p, char eye) {
  if (eye != 'R' && eye != 'L')
    throw InvalidInputError(Str("eye must be R or L, got '", std::string(1, eye), "'"));
  const Vec2 c = p.Components();
  PrismParts parts;
  parts.horizontal_dpt = std::abs(c.x());
  parts.vertical_dpt = std::abs(c.y());
  if (parts.horizontal_dpt > 1e-12) {
    const bool nasal = eye == 'R' ? c.x() > 0 : c.x() < 0;
    parts.horizontal_base = nasal ? "in" : "out";
  }
  if (parts.vertical_dpt > 1e-12) parts.vertical_base = c.y() > 0 ? "up" : "down";
  return parts;
}

Prism PrenticePrism(const Mat2& power_dpt, const Vec2& decentration_mm) {
  // A plus lens deviates light towards its optical centre: the base points back at it.
  const Vec2 base = -Symmetric(power_dpt) * (decentration_mm / 10.0);
  Prism p;
  p.prism_dpt = base.norm();
  if (p.prism_dpt >= 1e-12) {
    double deg = std::atan2(base.y(), base.x()) * kDegPerRad;
    if (deg < 0) deg += 360.0;
    p.base_deg = deg;
  }
  return p;
}

// --- Analytic surfaces and the trace --------------------------------------------------------

Mat2 SagSurface::Hessian(const Vec2& xy) const {
  constexpr double h = 1e-4;  // mm: truncation ~h^2 |g'''| and rounding ~1e-16/h both < 1e-9
  Mat2 m;
  m.col(0) = (Gradient(xy + Vec2(h, 0)) - Gradient(xy - Vec2(h, 0))) / (2 * h);
  m.col(1) = (Gradient(xy + Vec2(0, h)) - Gradient(xy - Vec2(0, h))) / (2 * h);
  return Symmetric(m);
}

BiconicSurface::BiconicSurface(double cx_per_mm, double cy_per_mm)
    : cx_(cx_per_mm), cy_(cy_per_mm) {
  if (!std::isfinite(cx_) || !std::isfinite(cy_))
    throw InvalidInputError("biconic curvatures must be finite");
}

double BiconicSurface::Sag(const Vec2& p) const {
  const double a = cx_ * p.x() * p.x() + cy_ * p.y() * p.y();
  const double b = cx_ * cx_ * p.x() * p.x() + cy_ * cy_ * p.y() * p.y();
  if (b >= 1.0) throw InvalidInputError(Str("biconic sag not real at (", p.x(), ", ", p.y(), ")"));
  return -a / (1.0 + std::sqrt(1.0 - b));
}

Vec2 BiconicSurface::Gradient(const Vec2& p) const {
  const double a = cx_ * p.x() * p.x() + cy_ * p.y() * p.y();
  const double b = cx_ * cx_ * p.x() * p.x() + cy_ * cy_ * p.y() * p.y();
  if (b >= 1.0) throw InvalidInputError(Str("biconic sag not real at (", p.x(), ", ", p.y(), ")"));
  const double s = std::sqrt(1.0 - b), q = (1.0 + s) * (1.0 + s);
  // d/dx of -a / (1 + s) with da/dx = 2 cx x and ds/dx = -cx^2 x / s.
  return Vec2(-(2 * cx_ * p.x() * (1 + s) + a * cx_ * cx_ * p.x() / s) / q,
              -(2 * cy_ * p.y() * (1 + s) + a * cy_ * cy_ * p.y() / s) / q);
}

Vec3 Intersect(const PlacedSurface& s, const Vec3& origin_mm, const Vec3& direction) {
  const Mat3 r = s.lens_from_own.RotationMatrix();
  const Vec3 o = r.transpose() * (origin_mm - s.lens_from_own.translation);
  const Vec3 e = r.transpose() * direction.normalized();
  double t = std::abs(e.z()) > 1e-12 ? -o.z() / e.z() : 0.0;
  for (int i = 0; i < 50; ++i) {
    const Vec3 q = o + t * e;
    const double g = q.z() - s.shape->Sag(q.head<2>());
    const double dg = e.z() - s.shape->Gradient(q.head<2>()).dot(e.head<2>());
    if (std::abs(dg) < 1e-14) break;
    const double step = g / dg;
    t -= step;
    if (std::abs(step) < 1e-13) return origin_mm + t * direction.normalized();
  }
  throw SolverError("ray does not meet the surface (Newton did not converge)");
}

SurfaceSample SampleAt(const PlacedSurface& s, const Vec3& point_mm) {
  const Mat3 r = s.lens_from_own.RotationMatrix();
  const Vec3 q = r.transpose() * (point_mm - s.lens_from_own.translation);
  const Vec2 g = s.shape->Gradient(q.head<2>());
  const double w = std::sqrt(1.0 + g.squaredNorm());
  SurfaceSample out;
  out.position_mm = point_mm;
  out.normal = r * Vec3(-g.x(), -g.y(), 1.0) / w;
  // A surface placed turned over (a back in its own frame) has its own +z towards the eye: the
  // sample is in the lens convention all the same, normal towards +z, convex from +z positive.
  const double side = out.normal.z() < 0 ? -1.0 : 1.0;
  out.normal *= side;
  out.t1 = (Vec3::UnitX() - Vec3::UnitX().dot(out.normal) * out.normal).normalized();
  out.t2 = out.normal.cross(out.t1);
  // Convex seen from +normal is positive: K(a, b) = -(a_xy)^T H (b_xy) / w for tangent vectors in
  // the own frame (a tangent vector's xy is its parameter vector on the graph z = sag(x, y)).
  const Mat2 h = s.shape->Hessian(q.head<2>());
  const Vec2 a = (r.transpose() * out.t1).head<2>(), b = (r.transpose() * out.t2).head<2>();
  out.curvature_per_mm << -a.dot(h * a), -a.dot(h * b), -b.dot(h * a), -b.dot(h * b);
  out.curvature_per_mm = side * Symmetric(out.curvature_per_mm) / w;
  return out;
}

Mat2 TangentCurvatureMatrixPerM(const PlacedSurface& s, const Vec3& point_mm) {
  return 1000.0 * SampleAt(s, point_mm).curvature_per_mm;
}

namespace {

struct ExitRay {
  Vec2 position_mm;  // on the plane normal to the chief ray at the back point, (e1, e2)
  Vec2 slope;        // transverse direction over longitudinal
};

ExitRay TraceOne(const PlacedSurface& front,
                 const PlacedSurface& back,
                 const Vec3& start,
                 const Vec3& d_in,
                 double n,
                 const SurfaceSample& at_back) {
  const Vec3 q1 = Intersect(front, start, d_in);
  const Vec3 d1 = Refract(d_in, SampleAt(front, q1).normal, 1.0, n);
  const Vec3 q2 = Intersect(back, q1, d1);
  const Vec3 d2 = Refract(d1, SampleAt(back, q2).normal, n, 1.0);
  // Straight on (or back) in air to the plane through the back point normal to the chief ray:
  // the vergence there is the back vertex power at that point.
  const Vec3& n2 = at_back.normal;
  const double s = (at_back.position_mm - q2).dot(n2) / d2.dot(n2);
  const Vec3 q = q2 + s * d2 - at_back.position_mm;
  const double along = -d2.dot(n2);
  return ExitRay{Vec2(q.dot(at_back.t1), q.dot(at_back.t2)),
                 Vec2(d2.dot(at_back.t1) / along, d2.dot(at_back.t2) / along)};
}

// The vergence (D) of the bundle of half width h: central differences of the slopes against the
// positions, V = -dS dP^-1 (a converging bundle's rays turn towards the chief ray).
Mat2 BundleVergence(const PlacedSurface& front,
                    const PlacedSurface& back,
                    const Vec3& front_point,
                    const Vec3& d_in,
                    double n,
                    const SurfaceSample& at_back,
                    double h) {
  const Vec3 a1 = (Vec3::UnitX() - Vec3::UnitX().dot(d_in) * d_in).normalized();
  const Vec3 a2 = d_in.cross(a1);
  const Vec3 start = front_point - 5.0 * d_in;  // 5 mm before the front, in air
  Mat2 dp, ds;
  const std::array<Vec3, 2> offsets = {a1, a2};
  for (int k = 0; k < 2; ++k) {
    const ExitRay plus = TraceOne(front, back, start + h * offsets[k], d_in, n, at_back);
    const ExitRay minus = TraceOne(front, back, start - h * offsets[k], d_in, n, at_back);
    dp.col(k) = plus.position_mm - minus.position_mm;
    ds.col(k) = plus.slope - minus.slope;
  }
  return -1000.0 * ds * dp.inverse();
}

}  // namespace

namespace {

// A narrow pencil along its chief ray: the reduced vergence (1/mm, converging positive) as a 3x3
// matrix acting on vectors normal to the ray (zero along it), so that a change of basis is a
// projection and no basis has to be carried from surface to surface.
struct Pencil {
  Vec3 direction;
  Mat3 vergence_per_mm = Mat3::Zero();
};

Eigen::Matrix<double, 3, 2> NormalBasis(const Vec3& along, const Vec3& hint) {
  Eigen::Matrix<double, 3, 2> b;
  Vec3 e1 = hint - hint.dot(along) * along;
  if (e1.norm() < 1e-9) e1 = along.unitOrthogonal();
  b.col(0) = e1.normalized();
  b.col(1) = along.cross(b.col(0));
  return b;
}

// Refraction of the pencil at a surface point (the generalized Coddington equation): with s1 in
// the plane of incidence and s2 normal to it in the tangent plane, w1, w1' the projections of s1
// normal to the incident and refracted rays (w2 = w2' = s2), P = diag(cos i, 1),
// P' = diag(cos i', 1):
//   P'^T L' P' = P^T L P + (n' cos i' - n cos i) K,
// K the surface's curvature in (s1, s2), lens convention (convex towards the incoming light
// positive for light travelling -z). At normal incidence it is L' = L + (n' - n) K.
Pencil RefractPencil(const Pencil& in, const SurfaceSample& at, double n_from, double n_to) {
  const Vec3& nn = at.normal;  // n.z > 0, against light travelling -z
  const Vec3 d = in.direction;
  const Vec3 d2 = Refract(d, nn, n_from, n_to);
  const double cos_i = std::abs(nn.dot(d)), cos_r = std::abs(nn.dot(d2));
  Vec3 s2 = d.cross(nn);
  s2 = s2.norm() > 1e-12 ? Vec3(s2.normalized()) : at.t2;
  const Vec3 s1 = s2.cross(nn);
  Eigen::Matrix<double, 3, 2> tangent, surface, w_in, w_out;
  tangent << at.t1, at.t2;
  surface << s1, s2;
  w_in << (s1 - s1.dot(d) * d).normalized(), s2;
  w_out << (s1 - s1.dot(d2) * d2).normalized(), s2;
  const Mat2 rot = tangent.transpose() * surface;  // (t1, t2) -> (s1, s2)
  const Mat2 k = rot.transpose() * at.curvature_per_mm * rot;
  const Mat2 p_in = Eigen::Vector2d(cos_i, 1.0).asDiagonal();
  const Mat2 p_out_inv = Eigen::Vector2d(1.0 / cos_r, 1.0).asDiagonal();
  const Mat2 l_in = w_in.transpose() * in.vergence_per_mm * w_in;
  const Mat2 l_out =
      p_out_inv * (p_in * l_in * p_in + (n_to * cos_r - n_from * cos_i) * k) * p_out_inv;
  return Pencil{d2, w_out * Symmetric(l_out) * w_out.transpose()};
}

// The pencil carried `distance_mm` along its ray in a medium of index n: L (I - d/n L)^-1.
Pencil TransferPencil(const Pencil& in, double distance_mm, double n) {
  const Eigen::Matrix<double, 3, 2> b = NormalBasis(in.direction, Vec3::UnitX());
  const Mat2 l = b.transpose() * in.vergence_per_mm * b;
  const Mat2 a = Mat2::Identity() - distance_mm / n * l;
  if (std::abs(a.determinant()) < 1e-15)
    throw SolverError("the pencil focuses inside the lens: no finite vergence at the back");
  return Pencil{in.direction, b * Symmetric(a.inverse() * l) * b.transpose()};
}

}  // namespace

Mat2 PencilBackVertexPower(const SurfaceSample& front_at,
                           const SurfaceSample& back_at,
                           double refractive_index) {
  ValidateRefractiveIndex(refractive_index);
  const double n = refractive_index;
  // The focimeter's chief ray inside the glass runs along the back's normal; before the front it
  // is that ray refracted backwards out of the front.
  const Vec3 inside = -back_at.normal;  // travelling towards -z
  const Vec3 incident = -Refract(-inside, front_at.normal, n, 1.0);
  Pencil p{incident, Mat3::Zero()};  // collimated
  p = RefractPencil(p, front_at, 1.0, n);
  p = TransferPencil(p, (back_at.position_mm - front_at.position_mm).norm(), n);
  p = RefractPencil(p, back_at, n, 1.0);
  Eigen::Matrix<double, 3, 2> basis;
  basis << back_at.t1, back_at.t2;  // the exit ray is the back's normal: its tangent plane
  return 1000.0 * Symmetric(basis.transpose() * p.vergence_per_mm * basis);
}

LensPointPower PowerThroughLens(const PlacedSurface& front,
                                const PlacedSurface& back,
                                const Vec2& back_xy_mm,
                                double refractive_index,
                                bool trace,
                                double bundle_half_width_mm) {
  ValidateRefractiveIndex(refractive_index);
  if (!front.shape || !back.shape) throw InvalidInputError("lens power: both surfaces needed");
  if (!(bundle_half_width_mm > 0)) throw InvalidInputError("lens power: bundle width must be > 0");
  const double n = refractive_index;
  LensPointPower out;
  out.back_point_mm = Intersect(back, Vec3(back_xy_mm.x(), back_xy_mm.y(), 0.0), -Vec3::UnitZ());
  const SurfaceSample s2 = SampleAt(back, out.back_point_mm);
  // The focimeter's chief ray traced backwards: along the back's normal into the glass (normal
  // incidence: undeviated), out through the front.
  const Vec3 u0 = TowardsFront(s2.normal);
  const Vec3 u1 = Refract(u0, s2.normal, 1.0, n);
  out.front_point_mm = Intersect(front, out.back_point_mm, u1);
  const SurfaceSample s1 = SampleAt(front, out.front_point_mm);
  const Vec3 u2 = Refract(u1, s1.normal, n, 1.0);
  out.prism = PrismOfDirections(u0, u2);
  out.thickness_mm = (out.front_point_mm - out.back_point_mm).norm();
  out.local_formula_dpt =
      BackVertexPower(FrontPowerMatrix(1000.0 * s1.curvature_per_mm, n),
                      BackPowerMatrix(1000.0 * s2.curvature_per_mm, n), out.thickness_mm, n);
  out.pencil_dpt = PencilBackVertexPower(s1, s2, n);
  if (!trace) return out;
  // Richardson on h and 2h: the central differences' h^2 error cancels.
  const Vec3 d_in = -u2;
  const Mat2 v1 =
      BundleVergence(front, back, out.front_point_mm, d_in, n, s2, bundle_half_width_mm);
  const Mat2 v2 =
      BundleVergence(front, back, out.front_point_mm, d_in, n, s2, 2 * bundle_half_width_mm);
  const Mat2 v = (4.0 * v1 - v2) / 3.0;
  out.traced_asymmetry_dpt = 0.5 * std::abs(v(0, 1) - v(1, 0));
  out.traced_dpt = Symmetric(v);
  return out;
}

// --- ExactSurfaces ---------------------------------------------------------------------------

namespace {

// The linear part of the frame's map, surface to lens (orthogonal; det -1 when mirrored).
Mat3 LinearPart(const SurfaceFrame& frame) {
  Mat3 m = frame.lens_from_surface.RotationMatrix();
  if (frame.mirrored_in_z) m.col(2) *= -1.0;
  return m;
}

Vec3 ToLens(const SurfaceFrame& frame, const Vec3& p) {
  return LinearPart(frame) * p + frame.lens_from_surface.translation;
}

}  // namespace

SurfaceSample SampleOf(const ExactSurface& surface, const Vec2& uv, const SurfaceFrame& frame) {
  const Mat3 l = LinearPart(frame);
  const SurfacePoint sp = surface.Evaluate(uv);
  const SurfaceCurvature c = surface.Curvature(uv);
  SurfaceSample out;
  out.position_mm = ToLens(frame, sp.position);
  // An orthogonal map carries the normal and keeps the sign of curvature relative to it (convex
  // seen from the normal's side stays so); the lens convention then wants the normal to +z.
  out.normal = (l * sp.normal).normalized();
  const double side = out.normal.z() < 0 ? -1.0 : 1.0;
  out.normal *= side;
  out.t1 = (Vec3::UnitX() - Vec3::UnitX().dot(out.normal) * out.normal).normalized();
  out.t2 = out.normal.cross(out.t1);
  if (c.umbilic) {
    out.curvature_per_mm = side * c.mean * Mat2::Identity();
    return out;
  }
  const Vec3 d1 = l * c.dir1, d2 = l * c.dir2;
  const Vec2 a(d1.dot(out.t1), d1.dot(out.t2)), b(d2.dot(out.t1), d2.dot(out.t2));
  out.curvature_per_mm = side * Symmetric(c.k1 * a * a.transpose() / a.squaredNorm() +
                                          c.k2 * b * b.transpose() / b.squaredNorm());
  return out;
}

SurfaceHit IntersectSurface(const ExactSurface& surface,
                            const SurfaceFrame& frame,
                            const Vec3& origin_mm,
                            const Vec3& direction,
                            const Vec2* seed_uv) {
  const Mat3 l = LinearPart(frame);
  const Vec3 o = l.transpose() * (origin_mm - frame.lens_from_surface.translation);
  const Vec3 e = l.transpose() * direction.normalized();
  double s = 0;
  Vec2 seed = seed_uv ? *seed_uv : Vec2::Zero();
  bool seeded = seed_uv != nullptr;
  for (int i = 0; i < 50; ++i) {
    const FootPoint f = surface.Project(o + s * e, seeded ? &seed : nullptr);
    const double along = e.dot(f.normal);
    if (std::abs(along) < 1e-9) break;
    seed = f.uv;
    seeded = true;
    if (std::abs(f.signed_distance_mm) < 1e-9) return SurfaceHit{f.uv, ToLens(frame, f.position)};
    s -= f.signed_distance_mm / along;
  }
  throw SolverError("the line does not meet the surface (foot-point Newton did not converge)");
}

ExactLensPoint PowerThroughLens(const ExactSurface& front,
                                const SurfaceFrame& front_frame,
                                const ExactSurface& back,
                                const SurfaceFrame& back_frame,
                                const Vec2& back_xy_mm,
                                double refractive_index) {
  ValidateRefractiveIndex(refractive_index);
  ExactLensPoint out;
  const SurfaceHit b =
      IntersectSurface(back, back_frame, Vec3(back_xy_mm.x(), back_xy_mm.y(), 0.0), -Vec3::UnitZ());
  out.back_uv = b.uv;
  out.back = SampleOf(back, b.uv, back_frame);
  const Vec3 u0 = out.back.normal;  // n.z > 0: into the glass towards the front
  const SurfaceHit f = IntersectSurface(front, front_frame, out.back.position_mm, u0);
  out.front_uv = f.uv;
  out.front = SampleOf(front, f.uv, front_frame);
  out.thickness_mm = (out.front.position_mm - out.back.position_mm).norm();
  out.prism = PrismOfDirections(u0, Refract(u0, out.front.normal, refractive_index, 1.0));
  out.power_dpt = PencilBackVertexPower(out.front, out.back, refractive_index);
  return out;
}

// --- Uncertainties --------------------------------------------------------------------------

BackVertexSensitivity BackVertexSensitivities(const Mat2& k_front_per_m,
                                              const Mat2& k_back_per_m,
                                              double thickness_mm,
                                              double refractive_index) {
  ValidateThickness(thickness_mm);
  auto fv = [&](double t, double n) {
    return BackVertexPower(FrontPowerMatrix(k_front_per_m, n), BackPowerMatrix(k_back_per_m, n), t,
                           n);
  };
  constexpr double dt = 1e-3, dn = 1e-5;  // the differences' error ~ step^2 * third derivative
  BackVertexSensitivity s;
  // A one-sided difference at t = 0 (no negative thickness), second order all the same.
  if (thickness_mm >= dt)
    s.per_mm = (fv(thickness_mm + dt, refractive_index) - fv(thickness_mm - dt, refractive_index)) /
               (2 * dt);
  else
    s.per_mm =
        (-3 * fv(thickness_mm, refractive_index) + 4 * fv(thickness_mm + dt, refractive_index) -
         fv(thickness_mm + 2 * dt, refractive_index)) /
        (2 * dt);
  s.per_index =
      (fv(thickness_mm, refractive_index + dn) - fv(thickness_mm, refractive_index - dn)) /
      (2 * dn);
  return s;
}

LensPowerUncertainty LensPowerUncertaintyOf(const PowerVectorUncertainty& surface,
                                            const BackVertexSensitivity& sensitivity,
                                            double u_thickness_mm,
                                            double u_index,
                                            double rx_cylinder_dpt) {
  for (double v : {surface.m_dpt, surface.j0_dpt, surface.j45_dpt, u_thickness_mm, u_index})
    if (!(std::isfinite(v) && v >= 0))
      throw InvalidInputError(Str("lens power uncertainties must be finite and >= 0, got ", v));
  const PowerVector dt = PowerVectorOf(sensitivity.per_mm),
                    dn = PowerVectorOf(sensitivity.per_index);
  auto rss = [&](double own, double by_t, double by_n) {
    return std::sqrt(own * own + by_t * by_t * u_thickness_mm * u_thickness_mm +
                     by_n * by_n * u_index * u_index);
  };
  const double u_m = rss(surface.m_dpt, dt.m_dpt, dn.m_dpt);
  const double u_j = std::max(rss(surface.j0_dpt, dt.j0_dpt, dn.j0_dpt),
                              rss(surface.j45_dpt, dt.j45_dpt, dn.j45_dpt));
  LensPowerUncertainty u;
  u.sphere_dpt = std::sqrt(u_m * u_m + u_j * u_j);
  u.cylinder_dpt = 2 * u_j;
  // A cylinder C turned by da moves J by C da (at right angles): u_a = u_J / C.
  u.axis_deg = std::abs(rx_cylinder_dpt) > kNoCylinderDpt
                   ? u_j / std::abs(rx_cylinder_dpt) * kDegPerRad
                   : std::numeric_limits<double>::infinity();
  return u;
}

// --- Criteria -------------------------------------------------------------------------------

namespace {

void ValidateUncertainty(const LensPowerUncertainty& u) {
  for (double v : {u.sphere_dpt, u.cylinder_dpt, u.addition_dpt, u.prism_dpt})
    if (!(std::isfinite(v) && v >= 0))
      throw InvalidInputError(Str("lens power uncertainties must be finite and >= 0, got ", v));
  // An infinite axis u (no prescribed cylinder, LensPowerUncertaintyOf) is allowed: an axis
  // criterion judged with it is indeterminate.
  if (!(u.axis_deg >= 0))
    throw InvalidInputError(Str("the axis uncertainty must be >= 0, got ", u.axis_deg));
}

Criterion JudgeOrNote(
    const std::string& name, double value, double limit, double u, const std::string& missing) {
  if (!std::isfinite(limit)) return Unjudged(name, limit, missing);
  return Judge(name, value, limit, 2.0 * u, 1, 1);
}

}  // namespace

double AnsiPrismToleranceDpt(const Mat2& rx_power_dpt, const Vec2& error_dpt) {
  const Eigen::SelfAdjointEigenSolver<Mat2> eig(0.5 * (rx_power_dpt + rx_power_dpt.transpose()));
  const double norm = error_dpt.norm();
  double within_1mm_dpt = 0;  // the prism a decentration of 1 mm gives in the error's direction
  if (norm < 1e-12) {
    within_1mm_dpt = 0.1 * eig.eigenvalues().cwiseAbs().minCoeff();
  } else {
    // |F^-1 e| for the unit error direction e: the decentration (cm) per prism dioptre.
    double s = 0;
    for (int i = 0; i < 2; ++i) {
      const double along = eig.eigenvectors().col(i).dot(error_dpt / norm);
      const double lambda = eig.eigenvalues()(i);
      if (std::abs(along) < 1e-12) continue;
      s = std::abs(lambda) < 1e-12 ? std::numeric_limits<double>::infinity()
                                   : s + along * along / (lambda * lambda);
      if (std::isinf(s)) break;
    }
    within_1mm_dpt = std::isinf(s) ? 0.0 : 0.1 / std::sqrt(s);
  }
  return std::max(kAnsiPrismToleranceDpt, within_1mm_dpt);
}

std::vector<Criterion> LensPowerCriteria(const LensPowerJudgeInput& in) {
  if (!in.drp_power_dpt) throw InvalidInputError("lens power criteria need the DRP's power");
  ValidateUncertainty(in.u);
  const StandardTables& tables = Tables(in.standard, in.lens_type);
  const SphereCylinder rx = InForm(in.rx.distance, CylinderForm::kMinus);
  // The tables' rows go by the prescription's power, not the measured one: the same lens
  // prescription gets the same tolerance whatever was made.
  const double meridian =
      std::max(std::abs(rx.sphere_dpt), std::abs(rx.sphere_dpt + rx.cylinder_dpt));
  const double cylinder = std::abs(rx.cylinder_dpt);
  const PowerComparison cmp = ComparePower(*in.drp_power_dpt, in.rx.distance);
  std::vector<Criterion> out;
  out.push_back(JudgeOrNote("DRP.sphere_error_dpt", cmp.meridian_error_dpt,
                            LookupTolerance(tables.sphere, meridian), in.u.sphere_dpt,
                            Str(tables.name, " has no sphere tolerance for ", meridian, " D")));
  out.push_back(JudgeOrNote(
      "DRP.cylinder_error_dpt", std::abs(cmp.cylinder_error_dpt),
      CylinderTolerance(tables, meridian, cylinder), in.u.cylinder_dpt,
      Str(tables.name, " has no cylinder tolerance for ", cylinder, " D at ", meridian, " D")));
  const double axis_limit = LookupTolerance(tables.axis_deg, cylinder);
  if (std::isfinite(axis_limit))  // no axis below the table's first bound: nothing to promise
    out.push_back(Judge("DRP.axis_error_deg", std::abs(cmp.axis_error_deg), axis_limit,
                        2.0 * in.u.axis_deg, 1, 1));
  if (in.rx.addition_dpt) {
    const double limit = LookupTolerance(tables.addition, *in.rx.addition_dpt);
    if (!in.nrp_power_dpt) {
      out.push_back(Unjudged("addition_error_dpt", limit, "no power at the NRP"));
    } else {
      const double add =
          PowerVectorOf(*in.nrp_power_dpt).m_dpt - PowerVectorOf(*in.drp_power_dpt).m_dpt;
      out.push_back(Judge("addition_error_dpt", std::abs(add - *in.rx.addition_dpt), limit,
                          2.0 * in.u.addition_dpt, 1, 1));
    }
  }
  if (in.prp_prism) {
    const double error = (in.prp_prism->Components() - in.rx_prism.Components()).norm();
    const Vec2 error_dpt = in.prp_prism->Components() - in.rx_prism.Components();
    if (in.standard == Standard::kAnsiZ80_1_2015)
      out.push_back(Judge("PRP.prism_dpt", error,
                          AnsiPrismToleranceDpt(PowerMatrixOf(in.rx.distance), error_dpt),
                          2.0 * in.u.prism_dpt, 1, 1));
    else
      out.push_back(Unjudged("PRP.prism_dpt", kNaN,
                             Str(tables.name, "'s prism tolerance is not in lensqc's tables")));
  }
  return out;
}

}  // namespace lensqc::qc
