// Reproducible sample lens designs for tests, benches and `lensqc make-sample`.
//
// Every sample is first a convex front surface: apex at the origin, optical axis +z, the surface
// below the apex (z = -sag), its parameter patch covering at least the blank's circle (plus 1 mm).
// With side = kBack it is then mirrored in z (z -> -z, poles mirrored, the same parameters): a
// concave back surface measured from +z (the lens on its front, material below, z = +sag). x, y
// and so a toric's axis and a progressive's reference points are unchanged; every curvature
// changes sign, so a mirrored progressive's surface addition seen from +z is -add_dpt.
// (The progressive's F puts z(0, 0) = -F(0), about 0.3 um below the origin with the defaults.)
// Parameters (u, v) are close to millimetres, (0, 0) at the apex; u runs along x and v along y
// except for a toric, whose u follows the meridian of the larger radius.
//
// - kSphere: radius R. An EXACT rational B-spline: a Geom_SphericalSurface with its poles on the
//   y axis, so that the lens patch lies around the regular equator, trimmed and converted by
//   GeomConvert, knots mapped affinely onto [-h, h] with h a multiple of 1/64 mm.
// - kToric: sphero-cylinder, radius radius_x_mm in the xz meridian and radius_y_mm in the yz
//   meridian, rotated by axis_deg about z. An EXACT rational B-spline of a torus patch at its outer
//   equator: minor radius min(Rx, Ry), major radius |Rx - Ry|.
// - kAsphere: conic of vertex radius R and conic constant k,
//     sag(r) = r^2 / (R (1 + sqrt(1 - (1 + k) r^2 / R^2))),
//   a bicubic polynomial B-spline interpolating z = -sag on a regular grid of grid_step_mm (a
//   complete cubic spline: the formula's slopes at the edges), knots at the grid nodes.
// - kProgressive: a progressive addition lens front surface, bicubic interpolation of
//     z(x, y) = z_base(x, y) - Phi(x, y) + 0.5 e(y) x^2 exp(-x^2 / (2 L^2)),
//   z_base the sphere of radius R_b = 1000 (n - 1) / base_dpt, L = y_fit - y_near.
//   The corridor profile: c(y) = c_max s(t), t = clamp((y_fit - y) / L, 0, 1),
//   s(t) = 6 t^5 - 15 t^4 + 10 t^3 (C2 smoothstep), F'' = c with F(y_fit) = F'(y_fit) = 0:
//     F = L^2 c_max (t^7/7 - t^6/2 + t^5/2)                       for 0 <= t <= 1,
//     F = L^2 c_max (1/7 + (t - 1)/2 + (t - 1)^2/2), t unclamped   below y_near, 0 above y_fit.
//   The lateral blend: Phi(x, y) = E[F(y + |x| Z)], Z standard normal, i.e. F smoothed along y by
//   a Gaussian whose standard deviation is the distance |x| from the corridor (closed form from
//   truncated normal moments of F's polynomial pieces). Phi(0, y) = F, Phi_x(0, y) = 0 and
//   Phi_xx(0, y) = Phi_yy(0, y) = c(y): to first order the corridor x = 0 is umbilic with the
//   add c(y); away from it the add's transition spreads over a width that grows with |x|, so the
//   astigmatism grows off the corridor at twice the add's gradient (Minkwitz's theorem, G.
//   Minkwitz, Optica Acta 10 (1963) 223-227; J. E. Sheedy et al., Optom. Vis. Sci. 82 (2005)
//   916-922) but stays bounded (below 0.8 of the add in a 60 mm aperture), and far below y_near,
//   where the blur sees only F's quadratic piece, the surface is again umbilic with the full add.
//   Exact terms: e(y) = z_yy / w^2 - z_xx of z_base - Phi on x = 0 (w^2 = 1 + z_y^2) makes the
//   corridor exactly umbilic (normal curvatures -z_xx / w = -z_yy / w^3), and c_max is solved
//   (fixed point) so that the profile's exact curvature at y_near is base + add: the near point's
//   mean surface power is base_dpt + add_dpt exactly, its cylinder 0. Elsewhere on the corridor
//   the add is A s(t) to first order in the slope (c_max is 8.6 % above A / (1000 (n - 1)) for the
//   defaults, so mid-corridor adds run up to 8 % above A s(t)).
#pragma once

#include <memory>
#include <string>

#include "core/exact_surface.h"

namespace lensqc::nurbs {

enum class SampleDesignKind { kSphere, kToric, kAsphere, kProgressive };
enum class SampleSide { kFront, kBack };

// "sphere", "toric", "asphere", "progressive"; the parser throws InvalidInputError on other names.
std::string ToString(SampleDesignKind kind);
SampleDesignKind ParseSampleDesignKind(const std::string& name);
// "front", "back"; the parser throws InvalidInputError on other names.
std::string ToString(SampleSide side);
SampleSide ParseSampleSide(const std::string& name);

struct SampleDesignSpec {
  SampleDesignKind kind = SampleDesignKind::kSphere;
  SampleSide side = SampleSide::kFront;  // kBack: the front surface mirrored in z (see above)
  double blank_diameter_mm = 70.0;  // the patch covers this circle plus 1 mm
  double radius_mm = 88.33;         // sphere radius; asphere vertex radius
  double radius_x_mm = 80.0;        // toric: radius in the xz meridian
  double radius_y_mm = 100.0;       // toric: radius in the yz meridian
  double axis_deg = 0.0;            // toric: rotation of the meridians about +z, counter-clockwise
  double conic_constant = 0.0;      // asphere: k (0 sphere, -1 paraboloid)
  double base_dpt = 5.0;            // progressive: base curve surface power
  double add_dpt = 2.0;             // progressive: addition A, 1.0 to 3.0 D
  double refractive_index = 1.53;   // progressive: n, converts dioptres to curvature
  double y_fit_mm = 4.0;            // progressive: top of the corridor (fitting cross side)
  double y_near_mm = -14.0;         // progressive: where the full add is reached
  double grid_step_mm = 0.5;  // asphere, progressive: interpolation grid step, a binary fraction;
                              // y_fit and y_near on grid nodes keep the PAL's error O(h^4)

  // Throws InvalidInputError naming the field if a value is out of range.
  void Validate() const;
};

// Sag-type closed forms of the samples (z = -sag at (x, y)), for tests and for reporting the
// interpolation error of the B-spline samples. Spheres and torics use their exact surface formula.
// A back surface's z is the front's negated.
double SampleDesignZ(const SampleDesignSpec& spec, double x_mm, double y_mm);

// Builds the sample. Throws InvalidInputError (via Validate) for an invalid spec.
std::shared_ptr<const ExactSurface> MakeSampleDesign(const SampleDesignSpec& spec);

}  // namespace lensqc::nurbs
