// Surface form tolerance figures of ISO 10110-5 (evaluated as ISO 14999-4 describes) from a
// deviation map over a circular aperture: sagitta error A, irregularity B, rotationally symmetric
// irregularity C, and the RMS figures RMSt, RMSi, RMSa.
//
// Definitions over the points within the aperture radius R (rho = r / R), deviation d in µm
// (docs/form.md):
// - tilt fit T: least squares of d by 1, x, y; RMSt = RMS(d - T).
// - best-fit sphere S: least squares of d by 1, x, y, x^2 + y^2. Its power term b rho^2 is the
//   departure that a change of the sphere's radius makes (to first order in the deviation);
//   sagitta error A = b (signed: the power term's value at the aperture edge minus at the centre;
//   positive where the edge lies further to +z than a surface of the design's radius);
//   its PV over the aperture is |A|.
// - irregularity e = d - S; B = PV(e) = max - min over the points; RMSi = RMS(e).
// - rotationally symmetric irregularity: the least-squares projection s(rho) of e onto the even
//   radial polynomials of order 0 to 2K (the radial Zernike polynomials R_2k^0, K = options
//   order / 2); C = PV of s over the points; RMSa = RMS(e - s), the non-rotationally-symmetric
//   part.
#pragma once

#include <string>
#include <vector>

#include "core/geometry.h"

namespace lensqc {

struct Iso10110Options {
  double radius_mm = 0.0;  // aperture radius R (> 0); 0: the largest radius among the points
  // The rotationally symmetric part is fitted up to rho^radial_order (even, 2..20).
  int radial_order = 8;
  // Validates; throws InvalidInputError naming the option.
  void Validate() const;
};

struct Iso10110Figures {
  double radius_mm = 0.0;                      // aperture radius used
  size_t count = 0;                            // points within the radius
  double sagitta_error_um = 0.0;               // A, signed (see the file comment); |A| is its PV
  double irregularity_pv_um = 0.0;             // B
  double rotational_irregularity_pv_um = 0.0;  // C
  double rms_total_um = 0.0;                   // RMSt: after piston and tilt
  double rms_irregularity_um = 0.0;            // RMSi: after the best-fit sphere
  double rms_asymmetric_um = 0.0;  // RMSa: the non-rotationally-symmetric part of the irregularity

  // "3/A(B/C) RMSt<Dt; RMSi<Di; RMSa<Da", each figure in µm rounded UP to 0.001 µm (1 nm), so
  // that the line reads as the tightest specification of this form that the surface meets;
  // A as |A|.
  std::string Notation() const;
};

// Computes the figures of values[i] (µm) at design xy_mm[i]. Points beyond R are ignored. Throws
// InvalidInputError if the sizes differ, a value is not finite, or fewer than radial_order / 2 + 4
// points (and not spread enough to determine the fits) lie within R.
Iso10110Figures ComputeIso10110Figures(const std::vector<Vec2>& xy_mm,
                                       const std::vector<double>& values_um,
                                       const Iso10110Options& options = {});

}  // namespace lensqc
