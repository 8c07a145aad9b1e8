// Surface power of an optical surface in dioptres, from its curvature.
//
// For refractive index n and principal curvatures k1 >= k2 (1/mm, positive when convex seen from
// the measured side, see exact_surface.h) the principal powers are P_i = (n - 1) * k_i * 1000 D.
//   mean sphere  S = (P1 + P2) / 2            = (n - 1) * H
//   cylinder     C = P1 - P2 >= 0             = (n - 1) * |k1 - k2|   (plus-cylinder form)
//   axis         the meridian of the weaker power P2 (the cylinder axis in plus-cylinder form),
//                in the TABO convention: degrees counter-clockwise from the +x axis as seen from
//                +z (looking at the front surface), in [0, 180). Undefined (reported as 0) when
//                C is below 1e-9 D.
#pragma once

#include <array>

#include "core/exact_surface.h"

namespace lensqc {

// Refractive indices offered by the CLI (crown glass, CR-39 like resins, polycarbonate, mid and
// high index). Any index in (1, 3) is accepted.
inline constexpr std::array<double, 6> kCommonIndices = {1.5, 1.53, 1.586, 1.6, 1.67, 1.74};
inline constexpr double kDefaultIndex = 1.5;

struct SurfacePower {
  double mean_sphere_dpt = 0;
  double cylinder_dpt = 0;
  double axis_deg = 0;         // TABO, [0, 180)
  double gaussian_per_m2 = 0;  // Gaussian curvature in 1/m^2 (for maps)
};

// Throws InvalidInputError if n is not in (1, 3).
void ValidateRefractiveIndex(double n);

SurfacePower PowerFromCurvature(const SurfaceCurvature& c, double refractive_index);

// Axis in TABO degrees of a tangent direction given in the design frame (projected onto xy).
double TaboAxisDeg(const Vec3& direction);

// Power vector (Thibos, Wheeler and Horner 1997) of a sphero-cylinder in plus-cylinder form:
// sphere S = the weaker principal power, cylinder C >= 0, axis a (TABO degrees, the meridian of
// S). The power in the meridian at angle t is S + C sin^2(t - a), and
//   M   = S + C/2                 (mean sphere)
//   J0  = -(C/2) cos(2a)          (positive: the stronger power lies along 0 deg / 180 deg, i.e.
//                                   with-the-rule for a plus cylinder at axis 90)
//   J45 = -(C/2) sin(2a)          (positive: the stronger power lies along 45 deg)
// Equivalently, with the power tensor P in the design frame's xy (P_xx the power along x):
// M = (P_xx + P_yy)/2, J0 = (P_xx - P_yy)/2, J45 = P_xy. Power vectors add and subtract like
// the tensors they stand for, so the difference of two of them is the error as one
// sphero-cylinder, where differences of cylinder magnitudes and of axes are not.
struct PowerVector {
  double m_dpt = 0;
  double j0_dpt = 0;
  double j45_dpt = 0;
};

PowerVector ToPowerVector(const SurfacePower& p);
inline PowerVector ToPowerVector(const SurfaceCurvature& c, double refractive_index) {
  return ToPowerVector(PowerFromCurvature(c, refractive_index));
}

// The inverse: mean sphere M, cylinder C = 2 sqrt(J0^2 + J45^2) >= 0 and the plus-cylinder axis
// a = atan2(-J45, -J0) / 2 in [0, 180) (0 when C is below 1e-9 D). gaussian_per_m2 is left 0
// (a power vector does not carry the surface's Gaussian curvature).
SurfacePower FromPowerVector(const PowerVector& v);
// The plus-cylinder sphere S = M - C/2 of a power vector.
double SphereOf(const PowerVector& v);

PowerVector operator-(const PowerVector& a, const PowerVector& b);
PowerVector operator+(const PowerVector& a, const PowerVector& b);

// The power error of `measured` against `design` as one sphero-cylinder: the power-vector
// difference measured - design (M, J0, J45), its magnitude expressed as a cylinder,
//   |dC| = 2 sqrt(dJ0^2 + dJ45^2)   (the plus cylinder that added to the design gives the
//                                     measured astigmatism),
// and that cylinder's axis in TABO degrees. Unlike |C_measured| - |C_design|, each component of
// the difference has zero mean under zero-mean noise, and the magnitude is zero only when the
// astigmatism (magnitude and axis) is as designed.
struct PowerError {
  PowerVector delta;                   // measured - design
  double mean_sphere_error_dpt = 0;    // delta.m_dpt
  double cylinder_error_dpt = 0;       // |dC| = 2 sqrt(dJ0^2 + dJ45^2) >= 0
  double cylinder_error_axis_deg = 0;  // axis of dC, TABO [0, 180); 0 when |dC| < 1e-9 D
};
PowerError VectorDifference(const PowerVector& measured, const PowerVector& design);

// Signed difference of two axes in degrees, wrapped into (-90, 90]: the rotation that takes
// `from_deg` to `to_deg` the short way round the half circle.
double AxisDifferenceDeg(double to_deg, double from_deg);

}  // namespace lensqc
