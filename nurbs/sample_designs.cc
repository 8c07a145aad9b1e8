#include "nurbs/sample_designs.h"

#include <BRepBuilderAPI_MakeFace.hxx>
#include <GeomConvert.hxx>
#include <Geom_BSplineSurface.hxx>
#include <Geom_RectangularTrimmedSurface.hxx>
#include <Geom_SphericalSurface.hxx>
#include <Geom_ToroidalSurface.hxx>
#include <Precision.hxx>
#include <Standard_Failure.hxx>
#include <TColStd_Array1OfInteger.hxx>
#include <TColStd_Array1OfReal.hxx>
#include <TColStd_Array2OfReal.hxx>
#include <TColgp_Array2OfPnt.hxx>
#include <TopoDS_Face.hxx>
#include <algorithm>
#include <cmath>
#include <gp.hxx>
#include <gp_Ax2.hxx>
#include <gp_Ax3.hxx>
#include <gp_Trsf.hxx>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "core/power.h"
#include "nurbs/complete_spline.h"
#include "nurbs/face_surface.h"

namespace lensqc::nurbs {
namespace {

// Rounds a parameter half-width up to a multiple of 1/64 mm, so that the end knots are exact in
// STEP and IGES.
double RoundUpBinary(double x) { return std::ceil(x * 64.0) / 64.0; }

double BlankRadius(const SampleDesignSpec& spec) { return 0.5 * spec.blank_diameter_mm + 1.0; }

// Half-width of the square interpolation grid of the polynomial samples.
double GridHalfWidth(const SampleDesignSpec& spec) {
  return std::ceil(BlankRadius(spec) / spec.grid_step_mm) * spec.grid_step_mm;
}

double SphereZ(double radius, double r2) { return -(radius - std::sqrt(radius * radius - r2)); }

// Same surface, knots mapped affinely so that the parameter box is [-hu, hu] x [-hv, hv].
Handle(Geom_BSplineSurface)
    Reparametrize(const Handle(Geom_BSplineSurface) & s, double hu, double hv) {
  TColStd_Array1OfReal uk(1, s->NbUKnots()), vk(1, s->NbVKnots());
  s->UKnots(uk);
  s->VKnots(vk);
  auto map = [](TColStd_Array1OfReal& k, double h) {
    const double k0 = k.First(), k1 = k.Last();
    for (int i = k.Lower(); i <= k.Upper(); ++i) k(i) = -h + 2 * h * (k(i) - k0) / (k1 - k0);
    k(k.Lower()) = -h;
    k(k.Upper()) = h;
  };
  map(uk, hu);
  map(vk, hv);
  TColgp_Array2OfPnt poles(1, s->NbUPoles(), 1, s->NbVPoles());
  s->Poles(poles);
  TColStd_Array2OfReal weights(1, s->NbUPoles(), 1, s->NbVPoles());
  s->Weights(weights);
  TColStd_Array1OfInteger um(1, s->NbUKnots()), vm(1, s->NbVKnots());
  s->UMultiplicities(um);
  s->VMultiplicities(vm);
  return new Geom_BSplineSurface(poles, weights, uk, vk, um, vm, s->UDegree(), s->VDegree());
}

// The lens patch of an elementary surface of revolution around u = pi, v = 0, as a B-spline with
// the parameter box [-hu, hu] x [-hv, hv] (mm-like).
Handle(Geom_BSplineSurface)
    ConvertPatch(const Handle(Geom_Surface) & s, double au, double av, double hu, double hv) {
  Handle(Geom_RectangularTrimmedSurface) patch =
      new Geom_RectangularTrimmedSurface(s, M_PI - au, M_PI + au, -av, av);
  return Reparametrize(GeomConvert::SurfaceToBSplineSurface(patch), hu, hv);
}

// Poles on the y axis, the patch on the equator around the apex (0, 0, 0): u along x, v along y.
Handle(Geom_BSplineSurface) MakeSphere(double radius, double rho) {
  const double hv = RoundUpBinary(std::asin(rho / radius) * radius);
  const double a = hv / radius;
  const gp_Ax3 frame(gp_Pnt(0, 0, -radius), gp_Dir(0, 1, 0), gp_Dir(0, 0, -1));
  return ConvertPatch(new Geom_SphericalSurface(frame, radius), a, a, hv, hv);
}

Handle(Geom_BSplineSurface) MakeToric(const SampleDesignSpec& spec, double rho) {
  const double big = std::max(spec.radius_x_mm, spec.radius_y_mm);
  const double minor = std::min(spec.radius_x_mm, spec.radius_y_mm);
  Handle(Geom_BSplineSurface) s;
  if (big - minor < 1e-9 * big) {
    s = MakeSphere(big, rho);
  } else {
    // Torus axis along y: the major circle runs through the xz plane (radius `big` along x at the
    // outer equator), the minor circle (radius `minor`) along y.
    const double hv = RoundUpBinary(std::asin(rho / minor) * minor);
    const double av = hv / minor;
    const double major = big - minor;
    const double hu =
        RoundUpBinary(std::asin(std::min(1.0, rho / (major + minor * std::cos(av)))) * big);
    const double au = hu / big;
    const gp_Ax3 frame(gp_Pnt(0, 0, -big), gp_Dir(0, 1, 0), gp_Dir(0, 0, -1));
    s = ConvertPatch(new Geom_ToroidalSurface(frame, major, minor), au, av, hu, hv);
  }
  // The built surface has `big` along x; turn it so that radius_x is in the xz meridian, then by
  // the axis.
  double angle_deg = spec.axis_deg + (spec.radius_y_mm > spec.radius_x_mm ? 90.0 : 0.0);
  if (angle_deg != 0.0) {
    gp_Trsf rot;
    rot.SetRotation(gp_Ax1(gp_Pnt(0, 0, 0), gp_Dir(0, 0, 1)), angle_deg * M_PI / 180.0);
    s->Transform(rot);
  }
  return s;
}

// Bicubic "complete" spline interpolation (complete_spline.h) of z = f(x, y) on a square grid:
// values at the nodes, the formula's first derivatives along the edges and its twist at the
// corners as end conditions, so that the error is O(h^4) up to the patch edges. Knots are the
// nodes (binary fractions).
Handle(Geom_BSplineSurface) MakeInterpolated(const SampleDesignSpec& spec) {
  const double w = GridHalfWidth(spec), step = spec.grid_step_mm;
  const int nodes = static_cast<int>(std::lround(2 * w / step)) + 1;
  const internal::CompleteSpline spline(-w, step, nodes);
  const std::vector<double>& node = spline.Nodes();
  const double e = 1e-3;  // central differences of the closed form
  const auto f = [&](double x, double y) { return SampleDesignZ(spec, x, y); };
  const auto fx = [&](double x, double y) { return (f(x + e, y) - f(x - e, y)) / (2 * e); };
  const auto fy = [&](double x, double y) { return (f(x, y + e) - f(x, y - e)) / (2 * e); };
  const auto fxy = [&](double x, double y) {
    return (f(x + e, y + e) - f(x + e, y - e) - f(x - e, y + e) + f(x - e, y - e)) / (4 * e * e);
  };
  const size_t last = node.size() - 1;
  internal::BicubicNodeData data;
  data.z.resize(nodes, nodes);
  data.zx.resize(2, nodes);
  data.zy.resize(nodes, 2);
  for (size_t i = 0; i < node.size(); ++i) {
    for (size_t j = 0; j < node.size(); ++j) data.z(i, j) = f(node[i], node[j]);
    data.zx(0, i) = fx(node[0], node[i]);
    data.zx(1, i) = fx(node[last], node[i]);
    data.zy(i, 0) = fy(node[i], node[0]);
    data.zy(i, 1) = fy(node[i], node[last]);
  }
  for (int end = 0; end < 2; ++end) {
    const double y = node[end == 0 ? 0 : last];
    data.zxy(0, end) = fxy(node[0], y);
    data.zxy(1, end) = fxy(node[last], y);
  }
  return internal::CompleteBicubicSurface(spline, spline, data);
}

// Progressive: the corridor's add profile in curvature (1/mm) for a given c_max, the profile F
// (F'' = c, F(y_fit) = F'(y_fit) = 0) as a polynomial in t = (y_fit - y) / L on each piece, and
// its derivative F'.
struct Corridor {
  double c = 0, F = 0, dF = 0;
};
Corridor ProgressiveCorridor(const SampleDesignSpec& spec, double c_max, double y) {
  const double len = spec.y_fit_mm - spec.y_near_mm;
  const double t_raw = (spec.y_fit_mm - y) / len;
  Corridor out;
  if (t_raw <= 0) return out;
  if (t_raw <= 1) {
    const double t = t_raw, t3 = t * t * t;
    out.c = c_max * t3 * (10 - 15 * t + 6 * t * t);
    out.F = len * len * c_max * t3 * t * t * (t * t / 7 - t / 2 + 0.5);
    out.dF = -len * c_max * t3 * t * (t * t - 3 * t + 2.5);
  } else {
    const double d = t_raw - 1;
    out.c = c_max;
    out.F = len * len * c_max * (1.0 / 7 + 0.5 * d + 0.5 * d * d);
    out.dF = -len * c_max * (0.5 + d);
  }
  return out;
}

// First and second derivatives on x = 0 of z_base - Phi (Phi_xx = Phi_yy = F'' = c there); x = 0 is
// a mirror line, so the principal directions are x and y, the normal curvatures -z_xx / w and
// -z_yy / w^3 with w^2 = 1 + slope^2.
struct CorridorSection {
  double slope = 0, z_xx = 0, z_yy = 0;
};
CorridorSection SectionAt(const SampleDesignSpec& spec, double c_max, double y) {
  const double base_r = 1000.0 * (spec.refractive_index - 1) / spec.base_dpt;
  const double rho = std::sqrt(base_r * base_r - y * y);
  const Corridor k = ProgressiveCorridor(spec, c_max, y);
  return {-y / rho - k.dF, -1 / rho - k.c, -base_r * base_r / (rho * rho * rho) - k.c};
}

// c_max such that the exact curvature of the corridor profile at y_near (an umbilic point: the
// mean curvature) is the base's plus add / (1000 (n - 1)); the slope there, which F' adds to,
// shortens a first-order add, so c_max is 8.6 % above it for the defaults. Fixed-point iteration
// (each step shrinks the error by 0.1 for the defaults, by 0.37 for base 10.3 D and add 3 D);
// NaN where 60 steps do not reach the add to 1e-12 of the target curvature.
double ProgressiveCMax(const SampleDesignSpec& spec) {
  const double base_r = 1000.0 * (spec.refractive_index - 1) / spec.base_dpt;
  const double target = 1 / base_r + spec.add_dpt / (1000.0 * (spec.refractive_index - 1));
  double c_max = spec.add_dpt / (1000.0 * (spec.refractive_index - 1));
  for (int i = 0; i < 60; ++i) {
    const CorridorSection s = SectionAt(spec, c_max, spec.y_near_mm);
    const double curvature = -s.z_yy / std::pow(1 + s.slope * s.slope, 1.5);
    if (std::abs(target - curvature) <= 1e-12 * target) return c_max;
    c_max += target - curvature;
  }
  return std::nan("");
}

// Truncated moments m[k] = integral over [a, b] of z^k phi(z) dz, k = 0..7, phi the standard
// normal density (a, b may be infinite): m[k] = a^(k-1) phi(a) - b^(k-1) phi(b) + (k-1) m[k-2].
void NormalMoments(double a, double b, double m[8]) {
  const auto phi = [](double z) {
    return std::isinf(z) ? 0.0 : std::exp(-0.5 * z * z) / std::sqrt(2 * M_PI);
  };
  const double pa = phi(a), pb = phi(b);
  m[0] = 0.5 * (std::erf(b / M_SQRT2) - std::erf(a / M_SQRT2));
  m[1] = pa - pb;
  double a_pow = 1, b_pow = 1;  // a^(k-1), b^(k-1) (only used where phi is not 0)
  for (int k = 2; k < 8; ++k) {
    a_pow *= pa == 0 ? 0 : a;
    b_pow *= pb == 0 ? 0 : b;
    m[k] = a_pow * pa - b_pow * pb + (k - 1) * m[k - 2];
  }
}

// E[P(t0 - beta Z); a <= Z <= b] for Z standard normal and P(t) = sum p[j] t^j, degree <= 7:
// P(t0 - beta z) = sum_k d_k (-beta z)^k with d_k = sum_j p_j C(j, k) t0^(j - k).
double PolynomialExpectation(const double p[8], double t0, double beta, double a, double b) {
  double m[8], d[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  NormalMoments(a, b, m);
  for (int j = 0; j < 8; ++j) {
    double t_pow = 1, binom = 1;  // t0^(j - k), C(j, k), k from j down to 0
    for (int k = j; k >= 0; --k) {
      d[k] += p[j] * binom * t_pow;
      t_pow *= t0;
      binom = binom * k / (j - k + 1);
    }
  }
  double sum = 0, scale = 1;
  for (int k = 0; k < 8; ++k, scale *= -beta) sum += d[k] * scale * m[k];
  return sum;
}

// Phi(x, y) = E[F(y + |x| Z)], F blurred along y by a Gaussian of standard deviation |x|, in
// closed form on F's two polynomial pieces (F = 0 above y_fit).
double BlurredCorridor(const SampleDesignSpec& spec, double c_max, double x, double y) {
  if (x == 0) return ProgressiveCorridor(spec, c_max, y).F;
  const double len = spec.y_fit_mm - spec.y_near_mm, s = len * len * c_max;
  const double t0 = (spec.y_fit_mm - y) / len, beta = std::abs(x) / len;
  // t = t0 - beta z: the corridor piece 0 <= t <= 1, the near piece t >= 1 (F in powers of t).
  const double corridor[8] = {0, 0, 0, 0, 0, 0.5 * s, -0.5 * s, s / 7};
  const double near_piece[8] = {s / 7, -0.5 * s, 0.5 * s, 0, 0, 0, 0, 0};
  const double z_near = (t0 - 1) / beta;
  return PolynomialExpectation(corridor, t0, beta, z_near, t0 / beta) +
         PolynomialExpectation(near_piece, t0, beta, -INFINITY, z_near);
}

void Require(bool ok, const char* field, const std::string& why) {
  if (!ok) throw InvalidInputError(Str("sample design: ", field, " ", why));
}

}  // namespace

std::string ToString(SampleDesignKind kind) {
  switch (kind) {
    case SampleDesignKind::kSphere:
      return "sphere";
    case SampleDesignKind::kToric:
      return "toric";
    case SampleDesignKind::kAsphere:
      return "asphere";
    case SampleDesignKind::kProgressive:
      return "progressive";
  }
  return "unknown";
}

std::string ToString(SampleSide side) { return side == SampleSide::kBack ? "back" : "front"; }

SampleSide ParseSampleSide(const std::string& name) {
  for (auto side : {SampleSide::kFront, SampleSide::kBack})
    if (name == ToString(side)) return side;
  throw InvalidInputError(Str("unknown sample side '", name, "' (expected front or back)"));
}

SampleDesignKind ParseSampleDesignKind(const std::string& name) {
  for (auto kind : {SampleDesignKind::kSphere, SampleDesignKind::kToric, SampleDesignKind::kAsphere,
                    SampleDesignKind::kProgressive})
    if (name == ToString(kind)) return kind;
  throw InvalidInputError(
      Str("unknown sample design '", name, "' (expected sphere, toric, asphere or progressive)"));
}

void SampleDesignSpec::Validate() const {
  const double rho = 0.5 * blank_diameter_mm + 1.0;
  Require(std::isfinite(blank_diameter_mm) && blank_diameter_mm > 0 && blank_diameter_mm <= 200,
          "blank_diameter_mm", "must be in (0, 200] mm");
  Require(std::isfinite(grid_step_mm) && grid_step_mm > 0 && grid_step_mm <= 10 &&
              std::floor(grid_step_mm * 1024) == grid_step_mm * 1024,
          "grid_step_mm", "must be a binary fraction k/1024 in (0, 10] mm");
  switch (kind) {
    case SampleDesignKind::kSphere:
      Require(std::isfinite(radius_mm) && radius_mm > rho, "radius_mm",
              Str("must exceed the blank radius plus 1 mm (", rho, " mm)"));
      break;
    case SampleDesignKind::kToric:
      Require(std::isfinite(radius_x_mm) && radius_x_mm > rho, "radius_x_mm",
              Str("must exceed the blank radius plus 1 mm (", rho, " mm)"));
      Require(std::isfinite(radius_y_mm) && radius_y_mm > rho, "radius_y_mm",
              Str("must exceed the blank radius plus 1 mm (", rho, " mm)"));
      Require(std::isfinite(axis_deg), "axis_deg", "must be finite");
      break;
    case SampleDesignKind::kAsphere: {
      Require(std::isfinite(radius_mm) && radius_mm > 0, "radius_mm", "must be positive");
      Require(std::isfinite(conic_constant), "conic_constant", "must be finite");
      // The square grid's corners must lie where the conic is defined.
      const double r = GridHalfWidth(*this) * std::sqrt(2.0);
      Require(
          1 - (1 + conic_constant) * r * r / (radius_mm * radius_mm) > 0, "radius_mm",
          Str("and conic_constant leave the conic undefined at the patch corner r = ", r, " mm"));
      break;
    }
    case SampleDesignKind::kProgressive: {
      Require(std::isfinite(add_dpt) && add_dpt >= 1.0 && add_dpt <= 3.0, "add_dpt",
              "must be in [1, 3] D");
      Require(std::isfinite(refractive_index) && refractive_index > 1 && refractive_index < 3,
              "refractive_index", "must be in (1, 3)");
      Require(std::isfinite(base_dpt) && base_dpt > 0, "base_dpt", "must be positive");
      Require(std::isfinite(y_fit_mm) && std::isfinite(y_near_mm) && y_fit_mm > y_near_mm,
              "y_near_mm", "must lie below y_fit_mm");
      const double base_r = 1000.0 * (refractive_index - 1) / base_dpt;
      const double r = GridHalfWidth(*this) * std::sqrt(2.0);
      Require(base_r > r, "base_dpt",
              Str("gives a base radius of ", base_r, " mm, below the patch corner r = ", r, " mm"));
      Require(std::isfinite(ProgressiveCMax(*this)), "y_near_mm",
              "puts the near point where the surface's slope leaves the add unreachable");
      break;
    }
  }
}

double SampleDesignZ(const SampleDesignSpec& spec, double x, double y) {
  if (spec.side == SampleSide::kBack) {
    SampleDesignSpec front = spec;
    front.side = SampleSide::kFront;
    return -SampleDesignZ(front, x, y);
  }
  const double r2 = x * x + y * y;
  switch (spec.kind) {
    case SampleDesignKind::kSphere:
      return SphereZ(spec.radius_mm, r2);
    case SampleDesignKind::kToric: {
      // Into the frame where radius `big` lies along x', then the torus with its axis along y'.
      const double big = std::max(spec.radius_x_mm, spec.radius_y_mm);
      const double minor = std::min(spec.radius_x_mm, spec.radius_y_mm);
      const double a =
          -(spec.axis_deg + (spec.radius_y_mm > spec.radius_x_mm ? 90.0 : 0.0)) * M_PI / 180;
      const double xp = std::cos(a) * x - std::sin(a) * y, yp = std::sin(a) * x + std::cos(a) * y;
      const double rho = (big - minor) + std::sqrt(minor * minor - yp * yp);
      return -big + std::sqrt(rho * rho - xp * xp);
    }
    case SampleDesignKind::kAsphere: {
      const double c = 1.0 / spec.radius_mm;
      return -c * r2 / (1 + std::sqrt(1 - (1 + spec.conic_constant) * c * c * r2));
    }
    case SampleDesignKind::kProgressive: {
      const double base_r = 1000.0 * (spec.refractive_index - 1) / spec.base_dpt;
      const double c_max = ProgressiveCMax(spec);
      // e(y) makes z_xx / w = z_yy / w^3 on x = 0 (w^2 = 1 + slope^2): an exact umbilic line.
      const CorridorSection k = SectionAt(spec, c_max, y);
      const double e = k.z_yy / (1 + k.slope * k.slope) - k.z_xx;
      const double len = spec.y_fit_mm - spec.y_near_mm;
      return SphereZ(base_r, r2) - BlurredCorridor(spec, c_max, x, y) +
             0.5 * e * x * x * std::exp(-0.5 * x * x / (len * len));
    }
  }
  return 0;
}

std::shared_ptr<const ExactSurface> MakeSampleDesign(const SampleDesignSpec& spec) {
  spec.Validate();
  const double rho = BlankRadius(spec);
  std::string what;
  switch (spec.kind) {
    case SampleDesignKind::kSphere:
      what = Str("sample sphere R ", spec.radius_mm, " mm");
      break;
    case SampleDesignKind::kToric:
      what = Str("sample toric Rx ", spec.radius_x_mm, " mm Ry ", spec.radius_y_mm, " mm axis ",
                 spec.axis_deg, " deg");
      break;
    case SampleDesignKind::kAsphere:
      what = Str("sample asphere R ", spec.radius_mm, " mm k ", spec.conic_constant);
      break;
    case SampleDesignKind::kProgressive:
      what = Str("sample progressive base ", spec.base_dpt, " D add ", spec.add_dpt, " D n ",
                 spec.refractive_index);
      break;
  }
  if (spec.side == SampleSide::kBack) what += " (back surface: mirrored in z, concave from +z)";
  try {
    Handle(Geom_BSplineSurface) s;
    switch (spec.kind) {
      case SampleDesignKind::kSphere:
        s = MakeSphere(spec.radius_mm, rho);
        break;
      case SampleDesignKind::kToric:
        s = MakeToric(spec, rho);
        break;
      case SampleDesignKind::kAsphere:
      case SampleDesignKind::kProgressive: {
        SampleDesignSpec front = spec;  // interpolates the front's z; a back is mirrored below
        front.side = SampleSide::kFront;
        s = MakeInterpolated(front);
        break;
      }
    }
    // The plane z = 0 (gp_Ax2's main direction is its normal): poles and weights mirrored.
    if (spec.side == SampleSide::kBack) s->Mirror(gp_Ax2(gp::Origin(), gp::DZ()));
    BRepBuilderAPI_MakeFace make(s, Precision::Confusion());
    if (!make.IsDone()) throw SolverError("MakeSampleDesign: could not make a face of " + what);
    return internal::MakeFaceSurface(make.Face(), what);
  } catch (const Standard_Failure& e) {
    throw SolverError(
        Str("MakeSampleDesign: OpenCASCADE failed on ", what, ": ", e.GetMessageString()));
  }
}

}  // namespace lensqc::nurbs
