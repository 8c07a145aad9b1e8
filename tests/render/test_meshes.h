// Meshes with known depths for the renderer tests (tests/render): height fields, a sphere cap and
// the exact eye depth along a pixel's ray, shared by the EGL and the software rasteriser's tests.
#pragma once

#include <algorithm>
#include <cmath>
#include <functional>
#include <vector>

#include "core/mesh.h"
#include "render/view.h"

namespace lensqc::render {

using HeightFunction = std::function<double(double, double)>;

// Grid mesh z = f(x, y) over [x0, x1] x [y0, y1] with nx x ny cells, two triangles each,
// counter-clockwise seen from +z.
inline Mesh HeightField(
    const HeightFunction& f, double x0, double x1, double y0, double y1, int nx, int ny) {
  Mesh mesh;
  for (int j = 0; j <= ny; ++j)
    for (int i = 0; i <= nx; ++i) {
      const double x = x0 + (x1 - x0) * i / nx, y = y0 + (y1 - y0) * j / ny;
      mesh.vertices.emplace_back(x, y, f(x, y));
    }
  auto at = [nx](int i, int j) { return static_cast<uint32_t>(j * (nx + 1) + i); };
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i) {
      mesh.triangles.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      mesh.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  return mesh;
}

inline Mesh Square(double x0, double x1, double y0, double y1, double z) {
  return HeightField([z](double, double) { return z; }, x0, x1, y0, y1, 1, 1);
}

constexpr double kSphereRadius = 50.0;
constexpr double kCapHalf = 20.0;  // the cap's grid spans +-20 mm in x and y
constexpr double kCapStep = 0.5;   // grid spacing
// Apex of the sphere cap at z = 5: z = 5 + sqrt(R^2 - r^2) - R.
inline double SphereCap(double x, double y) {
  return 5.0 + std::sqrt(kSphereRadius * kSphereRadius - x * x - y * y) - kSphereRadius;
}
inline Mesh SphereCapMesh() {
  const int n = static_cast<int>(2 * kCapHalf / kCapStep);
  return HeightField(SphereCap, -kCapHalf, kCapHalf, -kCapHalf, kCapHalf, n, n);
}

// Eye depth where the ray of pixel (col, row) meets the surface g(x) = 0, with g affine or
// quadratic along the ray (planes, spheres): solved in double from three points on the ray.
// Returns the nearest positive root, or NaN.
inline double RayDepth(const View& view, int col, int row, const std::function<double(const Vec3&)>& g) {
  const Vec2 pixel(col, row);
  const double d0 = view.near_mm, d1 = 0.5 * (view.near_mm + view.far_mm), d2 = view.far_mm;
  // g along the ray is a polynomial of degree <= 2 in the depth d: fit it through three depths.
  const double g0 = g(view.UnprojectDepth(pixel, d0)), g1 = g(view.UnprojectDepth(pixel, d1)),
               g2 = g(view.UnprojectDepth(pixel, d2));
  const double h = d1 - d0;
  const double a = (g2 - 2 * g1 + g0) / (2 * h * h);
  const double b = (g1 - g0) / h - a * (d1 + d0);
  const double c = g0 - a * d0 * d0 - b * d0;
  if (std::abs(a) < 1e-14) return -c / b;
  const double disc = b * b - 4 * a * c;
  if (disc < 0) return std::nan("");
  const double r1 = (-b - std::sqrt(disc)) / (2 * a), r2 = (-b + std::sqrt(disc)) / (2 * a);
  const double lo = std::min(r1, r2), hi = std::max(r1, r2);
  return lo > 0 ? lo : hi;
}

inline double SphereImplicit(const Vec3& x) {
  const Vec3 centre(0, 0, 5.0 - kSphereRadius);
  return (x - centre).squaredNorm() - kSphereRadius * kSphereRadius;
}

inline View PerspectiveAbove(double height_mm, int pixels, double fov_deg) {
  View view;
  view.projection = Projection::kPerspective;
  view.vertical_fov_deg = fov_deg;
  view.width_px = view.height_px = pixels;
  view.near_mm = 10.0;
  view.far_mm = 200.0;
  // Slightly oblique so that the depth is not symmetric.
  view.view_from_world = (Rigid3d::FromAxisAngle(Vec3(1, 0.5, 0), 0.15, Vec3::Zero()) *
                          Rigid3d(Eigen::Quaterniond::Identity(), Vec3(0, 0, -height_mm)));
  return view;
}

inline Aabb CapBox() {
  Aabb box;
  box.Extend(Vec3(-kCapHalf, -kCapHalf, -5.0));
  box.Extend(Vec3(kCapHalf, kCapHalf, 6.0));
  return box;
}

// The tilted plane z = 1 + 0.3 x - 0.2 y over +-40 mm (8 x 8 cells), which both renderers' tests
// draw in an oblique orthographic and a perspective view of 96 px: the views, and the largest
// difference of a drawn image from the plane's exact eye depth at each pixel centre.
inline double TiltedPlaneZ(double x, double y) { return 1.0 + 0.3 * x - 0.2 * y; }
inline Mesh TiltedPlaneMesh() { return HeightField(TiltedPlaneZ, -40, 40, -40, 40, 8, 8); }
inline std::vector<View> TiltedPlaneViews() {
  return {OrthographicViewAlong(CapBox(), Vec3(0.2, -0.1, -1), 96, 2.0),
          PerspectiveAbove(60.0, 96, 35.0)};
}
inline double WorstTiltedPlaneDepthError(const DepthImage& image, const View& view) {
  const auto g = [](const Vec3& p) { return p.z() - TiltedPlaneZ(p.x(), p.y()); };
  double worst = 0;
  for (int row = 0; row < image.height; ++row)
    for (int col = 0; col < image.width; ++col)
      worst = std::max(worst, std::abs(image.At(col, row) - RayDepth(view, col, row, g)));
  return worst;
}

}  // namespace lensqc::render
