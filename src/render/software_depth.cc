#include "render/software_depth.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "core/parallel.h"

namespace lensqc::render {
namespace {

// A vertex in the view: pixel coordinates (view.h's convention) and eye depth.
struct ScreenVertex {
  double px = 0, py = 0, depth = 0;
};

// Coverage in fixed point, as GPUs decide it: pixel coordinates snapped to 1/65536 px, edge
// functions in 128-bit integers, so that they are exact: the two triangles of an edge get the
// same value with opposite signs, and 0 exactly at both its ends. The snapping moves an edge by at
// most 2^-17 px (1 nm at the lens check's 0.17 mm pixels); depths are interpolated with the same
// exact weights.
__extension__ typedef __int128 Wide;
constexpr int kSubpixelBits = 16;
constexpr double kSubpixel = 65536.0;
// Beyond this many pixels from the image a vertex is not drawn (the products must fit 127 bits).
constexpr double kMaxPixels = 17592186044416.0;  // 2^44
constexpr double kMaxImagePixels = 16384.0 * 16384.0;  // the views' own limit (options: 16384 px)

// Bands of rows drawn in parallel (RasteriseDepth), one thread each at most: two a thread on the
// project's 2-core machine, so that a lens in the middle of the image keeps both busy.
constexpr int kBands = 4;
// Boxes narrower than this many pixels are scanned whole on each row (DrawSnapped).
constexpr int kNarrowBoxPx = 16;

struct Snapped {
  int64_t x = 0, y = 0;
};

bool Snap(const ScreenVertex& v, Snapped& s) {
  if (!(std::abs(v.px) < kMaxPixels) || !(std::abs(v.py) < kMaxPixels)) return false;  // NaN too
  s.x = static_cast<int64_t>(std::llround(v.px * kSubpixel));
  s.y = static_cast<int64_t>(std::llround(v.py * kSubpixel));
  return true;
}

// The edge a -> b of a counter-clockwise triangle: its function, positive on the interior side,
// at pixel centre (col, row), stepped along a row; `tie` decides a centre exactly on the edge: it
// counts as inside where the centre displaced by an infinitesimal (e, e^2) is (OpenGL's top-left
// rule, in effect), so a centre on an edge or at a vertex shared by triangles that cover its
// neighbourhood without overlap belongs to exactly one of them.
// `Int` holds the products: int64_t where every snapped coordinate is below 2^30 (16384 px, the
// common case: each product then below 2^62), else 128 bits.
template <typename Int>
struct Edge {
  int64_t ax = 0, ay = 0, dx = 0, dy = 0;
  bool tie = false;
  Edge(const Snapped& a, const Snapped& b)
      : ax(a.x), ay(a.y), dx(b.x - a.x), dy(b.y - a.y), tie(dy != 0 ? dy < 0 : dx > 0) {}
  Int At(int col, int row) const {
    const int64_t x = (static_cast<int64_t>(col) << kSubpixelBits) - ax;
    const int64_t y = (static_cast<int64_t>(row) << kSubpixelBits) - ay;
    return static_cast<Int>(dx) * y - static_cast<Int>(dy) * x;
  }
  // The change of At per pixel along a row.
  Int Step() const { return -static_cast<Int>(dy) * (int64_t{1} << kSubpixelBits); }
  bool Inside(Int e) const { return e > 0 || (e == 0 && tie); }
};

struct Target {
  const View* view = nullptr;
  std::vector<float>* depth = nullptr;  // nearest eye depth per pixel, +inf where none
  bool perspective = false;
  int row_begin = 0, row_end = 0;  // the band of rows drawn, [begin, end)
};

template <typename Int>
void DrawSnapped(const Target& t, const ScreenVertex& v0, const ScreenVertex& w1,
                 const ScreenVertex& w2, Snapped s0, Snapped s1, Snapped s2) {
  const Int area2 = static_cast<Int>(s1.x - s0.x) * (s2.y - s0.y) -
                    static_cast<Int>(s1.y - s0.y) * (s2.x - s0.x);
  if (area2 == 0) return;  // degenerate in the view: draws nothing
  // Counter-clockwise in pixel coordinates: the interior on every edge's left.
  const bool ccw = area2 > 0;
  const ScreenVertex& v1 = ccw ? w1 : w2;
  const ScreenVertex& v2 = ccw ? w2 : w1;
  if (!ccw) std::swap(s1, s2);
  const Edge<Int> e0(s1, s2), e1(s2, s0), e2(s0, s1);  // e_k faces vertex k
  const int width = t.view->width_px, height = t.view->height_px;
  const double min_x = std::max(std::min({v0.px, v1.px, v2.px}), 0.0);
  const double max_x = std::min(std::max({v0.px, v1.px, v2.px}), width - 1.0);
  const double min_y = std::max(std::min({v0.py, v1.py, v2.py}), 0.0);
  const double max_y = std::min(std::max({v0.py, v1.py, v2.py}), height - 1.0);
  if (!(min_x <= max_x) || !(min_y <= max_y)) return;
  // One pixel of slack each way: the snapped corners may lie a hair outside the unsnapped box.
  const int col0 = std::max(0, static_cast<int>(std::floor(min_x)) - 1);
  const int col1 = std::min(width - 1, static_cast<int>(std::ceil(max_x)) + 1);
  const int row0 = std::max(t.row_begin, static_cast<int>(std::floor(min_y)) - 1);
  const int row1 = std::min(t.row_end - 1, static_cast<int>(std::ceil(max_y)) + 1);
  if (row0 > row1) return;
  const double inv_area = 1.0 / static_cast<double>(ccw ? area2 : -area2);
  // Orthographic: the eye depth is linear in the image; perspective: its reciprocal is.
  const double q0 = t.perspective ? 1.0 / v0.depth : v0.depth;
  const double q1 = t.perspective ? 1.0 / v1.depth : v1.depth;
  const double q2 = t.perspective ? 1.0 / v2.depth : v2.depth;
  const double near = t.view->near_mm, far = t.view->far_mm;
  const Int step0 = e0.Step(), step1 = e1.Step(), step2 = e2.Step();
  float* depth = t.depth->data();
  for (int row = row0; row <= row1; ++row) {
    Int w0 = e0.At(col0, row), w1 = e1.At(col0, row), w2 = e2.At(col0, row);
    // The columns each edge can hold, from its value's zero along the row (in double, a pixel
    // wider each way; the exact test below decides), so that a thin triangle's box is not scanned
    // whole.
    double lo = 0, hi = col1 - col0;
    // A narrow box (most triangles of a fine mesh) is scanned whole: three divisions a row cost
    // more than the few pixels they would spare.
    if (col1 - col0 >= kNarrowBoxPx) {
      for (const auto& [w, step] :
           {std::pair{w0, step0}, std::pair{w1, step1}, std::pair{w2, step2}}) {
        if (step == 0) {
          if (w < 0) hi = -1;  // never inside on this row (0: the tie decides, per pixel)
          continue;
        }
        const double zero = -static_cast<double>(w) / static_cast<double>(step);
        if (step > 0) lo = std::max(lo, std::floor(zero) - 1);
        else hi = std::min(hi, std::ceil(zero) + 1);
      }
    }
    if (!(lo <= hi)) continue;
    const int skip = static_cast<int>(lo);
    w0 += step0 * skip, w1 += step1 * skip, w2 += step2 * skip;
    const int last = col0 + static_cast<int>(hi);
    for (int col = col0 + skip; col <= last; ++col, w0 += step0, w1 += step1, w2 += step2) {
      if (!e0.Inside(w0) || !e1.Inside(w1) || !e2.Inside(w2)) continue;
      const double q = (static_cast<double>(w0) * q0 + static_cast<double>(w1) * q1 +
                        static_cast<double>(w2) * q2) *
                       inv_area;
      const double d = t.perspective ? 1.0 / q : q;
      if (!(d >= near && d <= far)) continue;  // OpenGL's clip volume, boundaries included
      float& z = depth[static_cast<size_t>(row) * width + col];
      const float df = static_cast<float>(d);
      if (df < z) z = df;  // GL_LESS on a float depth: the first of equal depths stays
    }
  }
}

void DrawTriangle(const Target& t, const ScreenVertex& v0, const ScreenVertex& v1,
                  const ScreenVertex& v2) {
  Snapped s0, s1, s2;
  if (!Snap(v0, s0) || !Snap(v1, s1) || !Snap(v2, s2)) return;
  constexpr int64_t kSmall = int64_t{1} << 30;
  const bool small = std::max({std::abs(s0.x), std::abs(s0.y), std::abs(s1.x), std::abs(s1.y),
                               std::abs(s2.x), std::abs(s2.y)}) < kSmall;
  if (small) DrawSnapped<int64_t>(t, v0, v1, v2, s0, s1, s2);
  else DrawSnapped<Wide>(t, v0, v1, v2, s0, s1, s2);
}

// Pixel coordinates by View's own formula; NaN for a perspective point at or behind the camera
// plane (such a triangle is clipped first, DrawClipped).
ScreenVertex ToScreen(const View& view, const Vec3& x_in_view) {
  const Vec2 pixel = view.ProjectFromView(x_in_view);
  return {pixel.x(), pixel.y(), -x_in_view.z()};
}

// A perspective triangle reaching in front of the near plane: the part behind it (eye depth at
// least near_mm), as OpenGL clips, drawn as a fan.
void DrawClipped(const Target& t, const std::array<Vec3, 3>& in_view) {
  const double near = t.view->near_mm;
  std::vector<Vec3> kept;
  for (int i = 0; i < 3; ++i) {
    const Vec3& a = in_view[i];
    const Vec3& b = in_view[(i + 1) % 3];
    const double da = -a.z() - near, db = -b.z() - near;
    if (da >= 0) kept.push_back(a);
    if ((da >= 0) != (db >= 0)) {
      // From the inside end towards the outside one, whichever order the edge has here, so that
      // the two triangles of a shared edge cut it at the same point; on the plane exactly.
      const Vec3& in = da >= 0 ? a : b;
      const Vec3& out = da >= 0 ? b : a;
      const double d_in = std::max(da, db), d_out = std::min(da, db);
      Vec3 cut = in + (out - in) * (d_in / (d_in - d_out));
      cut.z() = -near;
      kept.push_back(cut);
    }
  }
  if (kept.size() < 3) return;
  std::vector<ScreenVertex> s;
  for (const Vec3& x : kept) s.push_back(ToScreen(*t.view, x));
  for (size_t i = 1; i + 1 < s.size(); ++i) DrawTriangle(t, s[0], s[i], s[i + 1]);
}

}  // namespace

DepthImage RasteriseDepth(const Mesh& mesh, const Rigid3d& world_from_mesh, const View& view) {
  view.Validate();
  mesh.Validate("RasteriseDepth mesh");
  if (static_cast<double>(view.width_px) * view.height_px > kMaxImagePixels)
    throw InvalidInputError(Str("RasteriseDepth: a ", view.width_px, " x ", view.height_px,
                                " px image is larger than 16384 x 16384 px"));
  const size_t n = mesh.vertices.size();
  const Rigid3d view_from_mesh = view.view_from_world * world_from_mesh;
  const bool perspective = view.projection == Projection::kPerspective;
  std::vector<Vec3> in_view(n);
  std::vector<ScreenVertex> screen(n);
  for (size_t i = 0; i < n; ++i) {
    in_view[i] = view_from_mesh * mesh.vertices[i];
    screen[i] = ToScreen(view, in_view[i]);  // not used where depth < near (below)
  }
  const size_t pixels = static_cast<size_t>(view.width_px) * view.height_px;
  std::vector<float> depth(pixels, std::numeric_limits<float>::infinity());
  // Bands of rows drawn in parallel, each by one thread over every triangle in the mesh's order:
  // a pixel is written by its band's thread alone, in the same order as by one thread, so the
  // image is the same on any number of threads. A triangle whose vertices all lie on one side of
  // a band (with a pixel of slack, as DrawSnapped's box) is passed over without being set up.
  const int bands = view.height_px >= 64 ? kBands : 1;
  ParallelFor(static_cast<size_t>(bands), [&](size_t begin, size_t end) {
    for (size_t band = begin; band < end; ++band) {
      Target target{&view, &depth, perspective};
      target.row_begin = static_cast<int>(band * view.height_px / bands);
      target.row_end = static_cast<int>((band + 1) * view.height_px / bands);
      const double above = target.row_begin - 2.0, below = target.row_end + 1.0;
      for (const auto& tri : mesh.triangles) {
        const ScreenVertex &a = screen[tri[0]], &b = screen[tri[1]], &c = screen[tri[2]];
        if (perspective && !(a.depth >= view.near_mm && b.depth >= view.near_mm &&
                             c.depth >= view.near_mm)) {
          DrawClipped(target, {in_view[tri[0]], in_view[tri[1]], in_view[tri[2]]});
          continue;
        }
        if ((a.py < above && b.py < above && c.py < above) ||
            (a.py > below && b.py > below && c.py > below))
          continue;
        DrawTriangle(target, a, b, c);
      }
    }
  }, {.min_items_per_thread = 1});
  DepthImage image;
  image.width = view.width_px;
  image.height = view.height_px;
  for (float& d : depth)
    if (!std::isfinite(d)) d = std::numeric_limits<float>::quiet_NaN();
  image.depth_mm = std::move(depth);
  return image;
}

}  // namespace lensqc::render
