// The cubic B-spline basis by Cox-de Boor, shared by the designs nurbs builds itself (the sample
// progressive lens, sag grids): plain arithmetic, no OpenCASCADE.
#pragma once

#include <vector>

namespace lensqc::nurbs {

// Value (deriv = 0) or first derivative (deriv = 1) of the cubic basis function i of the flat
// knot vector t at x (x below the last knot).
inline double CubicBasis(const std::vector<double>& t, int i, double x, int deriv = 0) {
  // Degree-0 to degree-3 triangle of the four spans around basis i.
  double n[4][5] = {};
  for (int k = 0; k < 4; ++k) n[0][k] = (t[i + k] <= x && x < t[i + k + 1]) ? 1.0 : 0.0;
  const auto ratio = [](double a, double b) { return b > 0 ? a / b : 0.0; };
  for (int p = 1; p <= 3; ++p)
    for (int k = 0; k + p < 4; ++k)
      n[p][k] = ratio(x - t[i + k], t[i + k + p] - t[i + k]) * n[p - 1][k] +
                ratio(t[i + k + p + 1] - x, t[i + k + p + 1] - t[i + k + 1]) * n[p - 1][k + 1];
  if (deriv == 0) return n[3][0];
  return 3 * (ratio(n[2][0], t[i + 3] - t[i]) - ratio(n[2][1], t[i + 4] - t[i + 1]));
}

}  // namespace lensqc::nurbs
