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
  double axis_deg = 0;       // TABO, [0, 180)
  double gaussian_per_m2 = 0;  // Gaussian curvature in 1/m^2 (for maps)
};

// Throws InvalidInputError if n is not in (1, 3).
void ValidateRefractiveIndex(double n);

SurfacePower PowerFromCurvature(const SurfaceCurvature& c, double refractive_index);

// Axis in TABO degrees of a tangent direction given in the design frame (projected onto xy).
double TaboAxisDeg(const Vec3& direction);

}  // namespace lensqc
