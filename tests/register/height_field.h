// Grid meshes of smooth, nowhere-symmetric height fields (mm), for the registration tests: the
// registration of such a surface is determined in all six degrees of freedom.
#pragma once

#include <cmath>
#include <functional>

#include "core/mesh.h"

namespace lensqc::testing {

inline double FreeformHeight(double x, double y) {
  return 6.0 * std::sin(x / 14.0) * std::cos(y / 11.0) + 0.004 * x * x - 0.003 * x * y;
}

// The same with a Gaussian bump at (8, -5).
inline double BumpedFreeformHeight(double x, double y) {
  return FreeformHeight(x, y) + 2.0 * std::exp(-((x - 8) * (x - 8) + (y + 5) * (y + 5)) / 60.0);
}

// Grid mesh of z = height(x, y) over [x0, x1] x [y0, y1] at step h, wound towards +z.
inline Mesh HeightFieldMesh(const std::function<double(double, double)>& height, double x0,
                            double x1, double y0, double y1, double h) {
  Mesh m;
  const int nx = int(std::lround((x1 - x0) / h)) + 1, ny = int(std::lround((y1 - y0) / h)) + 1;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      const double x = x0 + i * h, y = y0 + j * h;
      m.vertices.emplace_back(x, y, height(x, y));
    }
  for (int j = 0; j + 1 < ny; ++j)
    for (int i = 0; i + 1 < nx; ++i) {
      const uint32_t a = j * nx + i, b = a + 1, c = a + nx, d = c + 1;
      m.triangles.push_back({a, b, d});
      m.triangles.push_back({a, d, c});
    }
  return m;
}

}  // namespace lensqc::testing
