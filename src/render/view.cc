#include "render/view.h"

#include <cassert>
#include <cmath>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::render {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();

double TanHalfFov(const View& view) { return std::tan(0.5 * view.vertical_fov_deg * M_PI / 180.0); }
double Aspect(const View& view) { return static_cast<double>(view.width_px) / view.height_px; }

}  // namespace

void View::Validate() const {
  if (!view_from_world.translation.allFinite() || !view_from_world.rotation.coeffs().allFinite() ||
      std::abs(view_from_world.rotation.norm() - 1.0) > 1e-9)
    throw InvalidInputError("View.view_from_world: not a finite rigid transform");
  if (projection != Projection::kOrthographic && projection != Projection::kPerspective)
    throw InvalidInputError("View.projection: not a known projection");
  if (projection == Projection::kOrthographic) {
    if (!(half_width_mm > 0) || !std::isfinite(half_width_mm))
      throw InvalidInputError(Str("View.half_width_mm: ", half_width_mm, " (must be > 0)"));
    if (!(half_height_mm > 0) || !std::isfinite(half_height_mm))
      throw InvalidInputError(Str("View.half_height_mm: ", half_height_mm, " (must be > 0)"));
  } else if (!(vertical_fov_deg > 0 && vertical_fov_deg < 180)) {
    throw InvalidInputError(
        Str("View.vertical_fov_deg: ", vertical_fov_deg, " (must be in (0, 180))"));
  }
  if (width_px < 1) throw InvalidInputError(Str("View.width_px: ", width_px, " (must be >= 1)"));
  if (height_px < 1) throw InvalidInputError(Str("View.height_px: ", height_px, " (must be >= 1)"));
  // Depth 0 marks "no surface" in the renderer's targets, so every rendered depth must be > 0.
  if (!(near_mm > 0) || !std::isfinite(near_mm))
    throw InvalidInputError(Str("View.near_mm: ", near_mm, " (must be > 0)"));
  if (!(far_mm > near_mm) || !std::isfinite(far_mm))
    throw InvalidInputError(Str("View.far_mm: ", far_mm, " (must be > near_mm = ", near_mm, ")"));
}

Mat4 View::ClipFromView() const {
  const double n = near_mm, f = far_mm;
  Mat4 m = Mat4::Zero();
  if (projection == Projection::kOrthographic) {
    m(0, 0) = 1.0 / half_width_mm;
    m(1, 1) = 1.0 / half_height_mm;
    m(2, 2) = -2.0 / (f - n);
    m(2, 3) = -(f + n) / (f - n);
    m(3, 3) = 1.0;
  } else {
    const double t = TanHalfFov(*this);
    m(0, 0) = 1.0 / (Aspect(*this) * t);
    m(1, 1) = 1.0 / t;
    m(2, 2) = -(f + n) / (f - n);
    m(2, 3) = -2.0 * f * n / (f - n);
    m(3, 2) = -1.0;
  }
  return m;
}

Vec2 View::Project(const Vec3& x_in_world) const {
  return ProjectFromView(view_from_world * x_in_world);
}

Vec2 View::ProjectFromView(const Vec3& x) const {
  Vec2 ndc;
  if (projection == Projection::kOrthographic) {
    ndc = Vec2(x.x() / half_width_mm, x.y() / half_height_mm);
  } else {
    const double depth = -x.z();
    if (!(depth > 0)) return Vec2(kNan, kNan);
    const double t = TanHalfFov(*this);
    ndc = Vec2(x.x() / (depth * Aspect(*this) * t), x.y() / (depth * t));
  }
  // Window coordinate (ndc + 1) / 2 * size puts pixel i's centre at i + 0.5; ours puts it at i.
  return Vec2(0.5 * (ndc.x() + 1.0) * width_px - 0.5, 0.5 * (ndc.y() + 1.0) * height_px - 0.5);
}

double View::EyeDepth(const Vec3& x_in_world) const { return -(view_from_world * x_in_world).z(); }

Vec3 View::UnprojectDepth(const Vec2& pixel, double depth_mm) const {
  const Vec2 ndc(2.0 * (pixel.x() + 0.5) / width_px - 1.0,
                 2.0 * (pixel.y() + 0.5) / height_px - 1.0);
  Vec3 x_in_view;
  if (projection == Projection::kOrthographic) {
    x_in_view = Vec3(ndc.x() * half_width_mm, ndc.y() * half_height_mm, -depth_mm);
  } else {
    const double t = TanHalfFov(*this);
    x_in_view = Vec3(ndc.x() * depth_mm * Aspect(*this) * t, ndc.y() * depth_mm * t, -depth_mm);
  }
  return view_from_world.Inverse() * x_in_view;
}

bool SameView(const View& a, const View& b) {
  return a.view_from_world.rotation.coeffs() == b.view_from_world.rotation.coeffs() &&
         a.view_from_world.translation == b.view_from_world.translation &&
         a.projection == b.projection && a.half_width_mm == b.half_width_mm &&
         a.half_height_mm == b.half_height_mm && a.vertical_fov_deg == b.vertical_fov_deg &&
         a.width_px == b.width_px && a.height_px == b.height_px && a.near_mm == b.near_mm &&
         a.far_mm == b.far_mm;
}

View OrthographicViewAlong(const Aabb& world_bounds_of_both,
                           const Vec3& direction,
                           int pixels,
                           double margin_mm) {
  if (world_bounds_of_both.Empty() || !world_bounds_of_both.min.allFinite() ||
      !world_bounds_of_both.max.allFinite())
    throw InvalidInputError("OrthographicViewAlong: the bounding box is empty or not finite");
  if (!direction.allFinite() || direction.norm() == 0)
    throw InvalidInputError("OrthographicViewAlong: the viewing direction is zero or not finite");
  if (pixels < 1)
    throw InvalidInputError(Str("OrthographicViewAlong: pixels = ", pixels, " (must be >= 1)"));
  if (!(margin_mm > 0) || !std::isfinite(margin_mm))
    throw InvalidInputError(
        Str("OrthographicViewAlong: margin_mm = ", margin_mm, " (must be > 0)"));

  // The camera looks down its -z axis, so its z axis points against the viewing direction.
  const Vec3 z = -direction.normalized();
  // Up: the world axis least aligned with the direction (y first on ties, so a view along -z
  // keeps world x to the right and world y up).
  int up_axis = 1;
  for (int k : {0, 2})
    if (std::abs(z[k]) < std::abs(z[up_axis])) up_axis = k;
  Vec3 y = Vec3::Unit(up_axis);
  y = (y - y.dot(z) * z).normalized();
  const Vec3 x = y.cross(z);
  Mat3 world_from_view_rotation;
  world_from_view_rotation << x, y, z;
  const Mat3 rotation = world_from_view_rotation.transpose();

  Aabb rotated;  // the box's corners in the rotated (not yet translated) frame
  for (int i = 0; i < 8; ++i) {
    const Vec3 corner((i & 1) ? world_bounds_of_both.max.x() : world_bounds_of_both.min.x(),
                      (i & 2) ? world_bounds_of_both.max.y() : world_bounds_of_both.min.y(),
                      (i & 4) ? world_bounds_of_both.max.z() : world_bounds_of_both.min.z());
    rotated.Extend(rotation * corner);
  }
  const Vec3 extent = rotated.Extent();
  const Vec3 camera_in_rotated(0.5 * (rotated.min.x() + rotated.max.x()),
                               0.5 * (rotated.min.y() + rotated.max.y()),
                               rotated.max.z() + 2.0 * margin_mm);
  View view;
  view.view_from_world = Rigid3d(Eigen::Quaterniond(rotation), -camera_in_rotated);
  view.projection = Projection::kOrthographic;
  view.half_width_mm = view.half_height_mm = 0.5 * std::max(extent.x(), extent.y()) + margin_mm;
  view.width_px = view.height_px = pixels;
  view.near_mm = margin_mm;
  view.far_mm = extent.z() + 3.0 * margin_mm;
  return view;
}

float DepthImage::At(int col, int row) const {
  assert(col >= 0 && col < width && row >= 0 && row < height);
  return depth_mm[static_cast<size_t>(row) * width + col];
}

bool DepthImage::Covered(int col, int row) const { return !std::isnan(At(col, row)); }

size_t DepthImage::CoveredCount() const {
  size_t n = 0;
  for (float d : depth_mm) n += std::isnan(d) ? 0 : 1;
  return n;
}

OrthographicMap::OrthographicMap(const View& view, const Rigid3d& world_from_points) {
  if (view.projection != Projection::kOrthographic)
    throw InvalidInputError("OrthographicMap: the view is not orthographic");
  const Mat34 view_from_points = (view.view_from_world * world_from_points).ToMatrix3x4();
  const double sx = 0.5 * view.width_px / view.half_width_mm;
  const double sy = 0.5 * view.height_px / view.half_height_mm;
  m_.row(0) = sx * view_from_points.row(0);
  m_.row(1) = sy * view_from_points.row(1);
  m_.row(2) = -view_from_points.row(2);
  m_(0, 3) += 0.5 * view.width_px - 0.5;
  m_(1, 3) += 0.5 * view.height_px - 0.5;
}

std::optional<double> DepthImage::SampleBilinearAnyCase(double px, double py) const {
  if (!std::isfinite(px) || !std::isfinite(py)) return std::nullopt;
  const double x0 = std::floor(px), y0 = std::floor(py);
  const double fx = px - x0, fy = py - y0;
  // Far outside: avoid overflowing the int conversion below.
  if (x0 < -1 || y0 < -1 || x0 > width || y0 > height) return std::nullopt;
  const int ix = static_cast<int>(x0), iy = static_cast<int>(y0);
  const double weights[4] = {(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy};
  double value = 0.0;
  for (int k = 0; k < 4; ++k) {
    if (weights[k] == 0.0) continue;
    const int col = ix + (k & 1), row = iy + (k >> 1);
    if (col < 0 || col >= width || row < 0 || row >= height) return std::nullopt;
    const float d = At(col, row);
    if (std::isnan(d)) return std::nullopt;
    value += weights[k] * static_cast<double>(d);
  }
  return value;
}

std::optional<Vec3> DepthImage::SampleBilinearWithGradient(double px, double py) const {
  if (!(px >= 0 && py >= 0 && px < width - 1 && py < height - 1)) return std::nullopt;
  const int ix = static_cast<int>(px), iy = static_cast<int>(py);
  const double fx = px - ix, fy = py - iy;
  const double d00 = At(ix, iy), d10 = At(ix + 1, iy), d01 = At(ix, iy + 1),
               d11 = At(ix + 1, iy + 1);
  if (std::isnan(d00 + d10 + d01 + d11)) return std::nullopt;
  return Vec3((1 - fy) * ((1 - fx) * d00 + fx * d10) + fy * ((1 - fx) * d01 + fx * d11),
              (1 - fy) * (d10 - d00) + fy * (d11 - d01), (1 - fx) * (d01 - d00) + fx * (d11 - d10));
}

}  // namespace lensqc::render
