#include "render/software_depth.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::render {
namespace {

// A vertex in the view: pixel coordinates (view.h's convention) and eye depth.
struct ScreenVertex {
  double px = 0, py = 0, depth = 0;
};

// The edge function of (a, b) at p, positive where p lies left of a -> b, computed from the edge's
// two ends in their canonical (lexicographic) order so that both triangles of a shared edge get
// the same number; `sign` says whether that order is a -> b (+1) or b -> a (-1). fma keeps the
// value independent of how the compiler contracts multiplications.
struct Edge {
  double ax = 0, ay = 0, dx = 0, dy = 0;  // canonical first end and direction
  double sign = 1;                        // +1: interior on the canonical edge's left
  double tie = 0;                         // sign of the function's change along (e, e^2)

  Edge(const ScreenVertex& from, const ScreenVertex& to, double orientation) {
    const bool forward = from.px < to.px || (from.px == to.px && from.py < to.py);
    const ScreenVertex& a = forward ? from : to;
    const ScreenVertex& b = forward ? to : from;
    ax = a.px;
    ay = a.py;
    dx = b.px - a.px;
    dy = b.py - a.py;
    sign = forward ? orientation : -orientation;
    // d/dx of the canonical function is -dy, d/dy is dx: the displaced point decides a tie.
    tie = sign * (dy != 0 ? -dy : dx);
  }
  // The function with the interior positive.
  double At(double x, double y) const { return sign * std::fma(dx, y - ay, -(dy * (x - ax))); }
  // Whether a point whose function value is `v` counts as inside this edge.
  bool Inside(double v) const { return v > 0 || (v == 0 && tie > 0); }
};

struct Target {
  const View* view = nullptr;
  std::vector<double>* depth = nullptr;  // nearest eye depth per pixel, +inf where none
  bool perspective = false;
};

void DrawTriangle(const Target& t, const ScreenVertex& v0, const ScreenVertex& v1,
                  const ScreenVertex& v2) {
  const double area2 = (v1.px - v0.px) * (v2.py - v0.py) - (v1.py - v0.py) * (v2.px - v0.px);
  if (!(area2 != 0) || !std::isfinite(area2)) return;  // degenerate in the view: draws nothing
  const double orientation = area2 > 0 ? 1.0 : -1.0;
  const Edge e0(v1, v2, orientation), e1(v2, v0, orientation), e2(v0, v1, orientation);
  const int width = t.view->width_px, height = t.view->height_px;
  const double min_x = std::max(std::min({v0.px, v1.px, v2.px}), 0.0);
  const double max_x = std::min(std::max({v0.px, v1.px, v2.px}), width - 1.0);
  const double min_y = std::max(std::min({v0.py, v1.py, v2.py}), 0.0);
  const double max_y = std::min(std::max({v0.py, v1.py, v2.py}), height - 1.0);
  if (!(min_x <= max_x) || !(min_y <= max_y)) return;
  const int col0 = static_cast<int>(std::ceil(min_x)), col1 = static_cast<int>(std::floor(max_x));
  const int row0 = static_cast<int>(std::ceil(min_y)), row1 = static_cast<int>(std::floor(max_y));
  const double inv_area = 1.0 / std::abs(area2);
  // Orthographic: the eye depth is linear in the image; perspective: its reciprocal is.
  const double q0 = t.perspective ? 1.0 / v0.depth : v0.depth;
  const double q1 = t.perspective ? 1.0 / v1.depth : v1.depth;
  const double q2 = t.perspective ? 1.0 / v2.depth : v2.depth;
  const double near = t.view->near_mm, far = t.view->far_mm;
  double* depth = t.depth->data();
  for (int row = row0; row <= row1; ++row) {
    const double y = row;
    for (int col = col0; col <= col1; ++col) {
      const double x = col;
      const double w0 = e0.At(x, y), w1 = e1.At(x, y), w2 = e2.At(x, y);
      if (!e0.Inside(w0) || !e1.Inside(w1) || !e2.Inside(w2)) continue;
      const double q = (w0 * q0 + w1 * q1 + w2 * q2) * inv_area;
      const double d = t.perspective ? 1.0 / q : q;
      if (!(d >= near && d <= far)) continue;  // OpenGL's clip volume, boundaries included
      double& z = depth[static_cast<size_t>(row) * width + col];
      if (d < z) z = d;  // GL_LESS: the first of equal depths stays
    }
  }
}

ScreenVertex ToScreen(const View& view, const Vec3& x_in_view, double tan_half_fov) {
  ScreenVertex s;
  s.depth = -x_in_view.z();
  double ndc_x, ndc_y;
  if (view.projection == Projection::kOrthographic) {
    ndc_x = x_in_view.x() / view.half_width_mm;
    ndc_y = x_in_view.y() / view.half_height_mm;
  } else {
    const double aspect = static_cast<double>(view.width_px) / view.height_px;
    ndc_x = x_in_view.x() / (s.depth * aspect * tan_half_fov);
    ndc_y = x_in_view.y() / (s.depth * tan_half_fov);
  }
  s.px = 0.5 * (ndc_x + 1.0) * view.width_px - 0.5;  // as View::Project
  s.py = 0.5 * (ndc_y + 1.0) * view.height_px - 0.5;
  return s;
}

// A perspective triangle reaching in front of the near plane: the part behind it (eye depth at
// least near_mm), as OpenGL clips, drawn as a fan.
void DrawClipped(const Target& t, const std::array<Vec3, 3>& in_view, double tan_half_fov) {
  const double near = t.view->near_mm;
  std::vector<Vec3> kept;
  for (int i = 0; i < 3; ++i) {
    const Vec3& a = in_view[i];
    const Vec3& b = in_view[(i + 1) % 3];
    const double da = -a.z() - near, db = -b.z() - near;
    if (da >= 0) kept.push_back(a);
    if ((da >= 0) != (db >= 0)) kept.push_back(a + (b - a) * (da / (da - db)));
  }
  if (kept.size() < 3) return;
  std::vector<ScreenVertex> s;
  for (const Vec3& x : kept) s.push_back(ToScreen(*t.view, x, tan_half_fov));
  for (size_t i = 1; i + 1 < s.size(); ++i) DrawTriangle(t, s[0], s[i], s[i + 1]);
}

}  // namespace

DepthImage RasteriseDepth(const Mesh& mesh, const Rigid3d& world_from_mesh, const View& view) {
  view.Validate();
  const size_t n = mesh.vertices.size();
  for (const auto& tri : mesh.triangles)
    for (uint32_t v : tri)
      if (v >= n)
        throw InvalidInputError(Str("RasteriseDepth: a triangle names vertex ", v, " of ", n));
  const Rigid3d view_from_mesh = view.view_from_world * world_from_mesh;
  const bool perspective = view.projection == Projection::kPerspective;
  const double tan_half_fov = std::tan(0.5 * view.vertical_fov_deg * M_PI / 180.0);
  std::vector<Vec3> in_view(n);
  std::vector<ScreenVertex> screen(n);
  for (size_t i = 0; i < n; ++i) {
    in_view[i] = view_from_mesh * mesh.vertices[i];
    screen[i] = ToScreen(view, in_view[i], tan_half_fov);  // not used where depth < near (below)
  }
  const size_t pixels = static_cast<size_t>(view.width_px) * view.height_px;
  std::vector<double> depth(pixels, std::numeric_limits<double>::infinity());
  const Target target{&view, &depth, perspective};
  for (const auto& tri : mesh.triangles) {
    const ScreenVertex &a = screen[tri[0]], &b = screen[tri[1]], &c = screen[tri[2]];
    if (perspective && !(a.depth >= view.near_mm && b.depth >= view.near_mm &&
                         c.depth >= view.near_mm)) {
      DrawClipped(target, {in_view[tri[0]], in_view[tri[1]], in_view[tri[2]]}, tan_half_fov);
      continue;
    }
    DrawTriangle(target, a, b, c);
  }
  DepthImage image;
  image.width = view.width_px;
  image.height = view.height_px;
  image.depth_mm.resize(pixels);
  for (size_t i = 0; i < pixels; ++i)
    image.depth_mm[i] = std::isfinite(depth[i]) ? static_cast<float>(depth[i])
                                                : std::numeric_limits<float>::quiet_NaN();
  return image;
}

}  // namespace lensqc::render
