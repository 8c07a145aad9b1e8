// A camera for depth rendering and the depth images it produces, in double precision, with no
// graphics types: the registration looks points up in a fixed depth image through these.
//
// Camera frame ("view"): OpenGL convention, x right, y up, the camera looks down its -z axis.
// Depth is ALWAYS the linear eye-space depth in mm: depth = -z of the point in the view frame (the
// distance along the viewing axis, not along the ray), for both projections.
//
// Pixel convention: column i counts from the left (view -x side), row j from the BOTTOM (view -y
// side), as OpenGL stores images; flip rows for top-down image formats. Pixel coordinates (px, py)
// put the CENTRE of pixel (i, j) at (i, j); the image spans [-0.5, width - 0.5] x
// [-0.5, height - 0.5]. A pixel's depth is the surface's depth at its centre (OpenGL samples at
// pixel centres).
#pragma once

#include <cmath>
#include <cstddef>
#include <optional>
#include <vector>

#include "core/geometry.h"
#include "core/rigid3.h"

namespace lensqc::render {

enum class Projection {
  kOrthographic,  // parallel rays along -z; the image covers +-half_width_mm x +-half_height_mm
  kPerspective,   // rays through the view frame's origin; vertical_fov_deg wide vertically
};

// Fixed by the caller for a whole optimisation (from the bounds of the surfaces it draws and
// compares): never adapt the near and far planes between evaluations, depths would not be
// comparable.
struct View {
  Rigid3d view_from_world;  // x_in_view = view_from_world * x_in_world
  Projection projection = Projection::kOrthographic;
  double half_width_mm = 10.0;     // orthographic: half the image width in mm
  double half_height_mm = 10.0;    // orthographic: half the image height in mm
  double vertical_fov_deg = 30.0;  // perspective: full vertical field of view; pixels square
  int width_px = 256;              // image width in pixels
  int height_px = 256;             // image height in pixels
  double near_mm = 1.0;            // depth of the near clipping plane, > 0
  double far_mm = 100.0;           // depth of the far clipping plane, > near_mm

  // Throws InvalidInputError naming the field.
  void Validate() const;

  // OpenGL projection matrix clip_from_view (depth near -> -1, far -> +1 in NDC).
  Mat4 ClipFromView() const;

  // Pixel coordinates of a world point (see the pixel convention above). Perspective: NaN for a
  // point at or behind the camera plane. Points outside the image get coordinates outside it.
  Vec2 Project(const Vec3& x_in_world) const;
  // The same of a point given in the view frame (view_from_world already applied).
  Vec2 ProjectFromView(const Vec3& x_in_view) const;
  // Linear eye depth of a world point in mm (-z in the view frame).
  double EyeDepth(const Vec3& x_in_world) const;
  // The world point at pixel coordinates `pixel` and eye depth `depth_mm`: the inverse of
  // (Project, EyeDepth).
  Vec3 UnprojectDepth(const Vec2& pixel, double depth_mm) const;
};

// Whether two views are the same in every field, exactly: an image drawn in one is an image of
// the other (the renderer's cache of drawn meshes, the registration's images drawn beforehand).
bool SameView(const View& a, const View& b);

// An orthographic view looking along `direction` (world frame, need not be unit) that shows the
// whole box with `margin_mm` to spare on every side, square pixels, `pixels` x `pixels`. Near and
// far enclose the box with margin_mm beyond its front and back faces (the box occupies depths
// [2 * margin_mm, 2 * margin_mm + its depth extent]). The view's up axis is the world axis least
// aligned with `direction`, made orthogonal to it. Throws InvalidInputError for an empty box, a
// zero direction, pixels < 1 or margin_mm <= 0.
View OrthographicViewAlong(const Aabb& world_bounds_of_both,
                           const Vec3& direction,
                           int pixels,
                           double margin_mm);

// One orthographic view and one pose of a point set folded into a single affine map: a point of
// the set goes to (px, py, eye depth) by View::Project's and EyeDepth's formulas with the pose
// applied first. The inner loop of the registrations' depth lookups.
class OrthographicMap {
 public:
  // Throws InvalidInputError for a perspective view.
  OrthographicMap(const View& view, const Rigid3d& world_from_points);
  // (px, py, eye depth in mm) of a point given in the set's frame.
  Vec3 operator()(const Vec3& p) const { return m_.leftCols<3>() * p + m_.col(3); }
  // The derivative of (px, py, eye depth) with respect to the point.
  Mat3 Linear() const { return m_.leftCols<3>(); }

 private:
  Mat34 m_;
};

// A width x height image of linear eye depths in mm; NaN where no surface was rendered.
struct DepthImage {
  int width = 0;                // pixels
  int height = 0;               // pixels
  std::vector<float> depth_mm;  // row-major, row 0 at the bottom; NaN where no surface

  // Depth of pixel (col, row), NaN where no surface. No bounds check beyond an assert.
  float At(int col, int row) const;
  bool Covered(int col, int row) const;
  // Number of pixels with a surface.
  size_t CoveredCount() const;

  // Bilinear interpolation at pixel coordinates (centre of pixel (i, j) at (i, j)), in double.
  // nullopt where a pixel that gets a non-zero weight lies outside the image or has no surface:
  // the surface must be known at all the pixels the value is made of.
  std::optional<double> SampleBilinear(double px, double py) const {
    // Inline for the common case, all four pixels inside and covered (the registrations' inner
    // loops); the rest, where a zero weight may spare an uncovered pixel, out of line.
    if (px >= 0 && py >= 0 && px < width - 1 && py < height - 1) {
      const int ix = static_cast<int>(px), iy = static_cast<int>(py);
      const double fx = px - ix, fy = py - iy;
      const float* d = depth_mm.data() + static_cast<size_t>(iy) * width + ix;
      const double d00 = d[0], d10 = d[1], d01 = d[width], d11 = d[width + 1];
      if (!std::isnan(d00 + d10 + d01 + d11))
        return (1 - fx) * (1 - fy) * d00 + fx * (1 - fy) * d10 + (1 - fx) * fy * d01 +
               fx * fy * d11;
    }
    return SampleBilinearAnyCase(px, py);
  }
  // The bilinear value and its derivatives along px and py, (value, d/dpx, d/dpy), where all four
  // pixels around (px, py) lie inside the image and have a surface; nullopt otherwise.
  std::optional<Vec3> SampleBilinearWithGradient(double px, double py) const;

 private:
  std::optional<double> SampleBilinearAnyCase(double px, double py) const;
};

}  // namespace lensqc::render
