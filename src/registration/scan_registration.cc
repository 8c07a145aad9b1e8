#include "registration/scan_registration.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <utility>

#include "core/errors.h"
#include "core/hash.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/statistics.h"
#include "core/timer.h"
#include "registration/pose_params.h"
#include "registration/thinning.h"
#include "render/depth_renderer.h"
#include "render/view.h"

namespace lensqc::registration {
namespace {

constexpr double kDeg = M_PI / 180.0;

// Points bucketed in cubic cells of side `cell`: sorted by cell, with an open-addressing table from
// a cell to its run of points. "Is there a point within r <= cell" looks at the 27 cells around
// the query only.
class VoxelHash {
 public:
  VoxelHash(const std::vector<Vec3>& points, double cell) : cell_(cell) {
    std::vector<std::pair<uint64_t, uint32_t>> keyed(points.size());
    for (uint32_t i = 0; i < points.size(); ++i) keyed[i] = {Key(Cell(points[i])), i};
    std::sort(keyed.begin(), keyed.end());
    size_t cells = 0;
    for (size_t i = 0; i < keyed.size(); ++i)
      if (i == 0 || keyed[i].first != keyed[i - 1].first) ++cells;
    size_t capacity = 16;
    while (capacity < 2 * cells) capacity *= 2;
    table_.assign(capacity, Run{kEmpty, 0, 0});
    mask_ = capacity - 1;
    sorted_.resize(keyed.size());
    index_.resize(keyed.size());
    size_t slot = 0;
    for (size_t i = 0; i < keyed.size(); ++i) {
      sorted_[i] = points[keyed[i].second];
      index_[i] = keyed[i].second;
      if (i == 0 || keyed[i].first != keyed[i - 1].first) {
        slot = Fmix64(keyed[i].first) & mask_;
        while (table_[slot].key != kEmpty) slot = (slot + 1) & mask_;
        table_[slot] = Run{keyed[i].first, uint32_t(i), uint32_t(i)};
      }
      table_[slot].end = uint32_t(i + 1);
    }
  }
  // Index of the nearest point within `r` (<= cell), or -1.
  int64_t Nearest(const Vec3& q, double r) const {
    const Eigen::Vector3i c = Cell(q);
    double best = r * r;
    int64_t found = -1;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const Run* run = Find(Key(c + Eigen::Vector3i(dx, dy, dz)));
          if (run == nullptr) continue;
          for (uint32_t i = run->begin; i < run->end; ++i) {
            const double d2 = (sorted_[i] - q).squaredNorm();
            if (d2 <= best) best = d2, found = index_[i];
          }
        }
    return found;
  }
  // Whether some point lies within `r` (<= cell) of q: the query's own cell first, and done at
  // the first one found.
  bool AnyWithin(const Vec3& q, double r) const {
    const Eigen::Vector3i c = Cell(q);
    const double r2 = r * r;
    static constexpr int kOrder[3] = {0, -1, 1};
    for (int dx : kOrder)
      for (int dy : kOrder)
        for (int dz : kOrder) {
          const Run* run = Find(Key(c + Eigen::Vector3i(dx, dy, dz)));
          if (run == nullptr) continue;
          for (uint32_t i = run->begin; i < run->end; ++i)
            if ((sorted_[i] - q).squaredNorm() <= r2) return true;
        }
    return false;
  }

 private:
  struct Run {
    uint64_t key;
    uint32_t begin, end;  // of the cell's points in sorted_
  };
  static constexpr uint64_t kEmpty = ~uint64_t(0);  // Key() uses 63 bits: never a cell's key

  Eigen::Vector3i Cell(const Vec3& p) const {
    return Eigen::Vector3i(int(std::floor(p.x() / cell_)), int(std::floor(p.y() / cell_)),
                           int(std::floor(p.z() / cell_)));
  }
  static uint64_t Key(const Eigen::Vector3i& c) {
    return (uint64_t(c.x() & 0x1FFFFF) << 42) | (uint64_t(c.y() & 0x1FFFFF) << 21) |
           uint64_t(c.z() & 0x1FFFFF);
  }
  const Run* Find(uint64_t key) const {
    for (size_t slot = Fmix64(key) & mask_;; slot = (slot + 1) & mask_) {
      if (table_[slot].key == key) return &table_[slot];
      if (table_[slot].key == kEmpty) return nullptr;
    }
  }

  double cell_;
  std::vector<Vec3> sorted_;     // the points, sorted by cell
  std::vector<uint32_t> index_;  // their indices in the input
  std::vector<Run> table_;       // open addressing, at most half full
  size_t mask_ = 0;
};

// At most `n` points of `v`, evenly strided.
std::vector<uint32_t> Stride(size_t size, size_t n) {
  std::vector<uint32_t> idx;
  const size_t step = std::max<size_t>(1, size / std::max<size_t>(1, n));
  for (size_t i = 0; i < size; i += step) idx.push_back(uint32_t(i));
  return idx;
}

// The overlap of the two surfaces in the world frame: vertices of each within `distance` of the
// other, with their normals (fixed's normals as the fixed scan oriented them).
struct Overlap {
  std::vector<Vec3> points;   // both sides, world frame
  std::vector<Vec3> normals;  // unit, world frame (fixed side only: moving's would double-count)
  Vec3 centroid = Vec3::Zero();
};

// Per query point (transformed by `pose`), whether `hash` holds a point within `distance`.
std::vector<uint8_t> HasNeighbour(const VoxelHash& hash,
                                  const std::vector<Vec3>& queries,
                                  const Rigid3d& pose,
                                  double distance) {
  std::vector<uint8_t> near(queries.size(), 0);
  ParallelFor(queries.size(), [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) near[i] = hash.AnyWithin(pose * queries[i], distance);
  });
  return near;
}

// The overlap: fixed vertices near a moving one and moving vertices near a fixed one (at most
// 20 000 of each, strided), in the frame of the inputs. `fixed_hash` holds `fixed` with cells of
// `distance`.
Overlap FindOverlap(const std::vector<Vec3>& fixed,
                    const VoxelHash& fixed_hash,
                    const std::vector<Vec3>& fixed_normals,
                    const std::vector<Vec3>& moving,
                    double distance) {
  constexpr size_t kMaxPoints = 20000;
  auto strided = [&](const std::vector<Vec3>& points, std::vector<uint32_t>& index) {
    index = Stride(points.size(), kMaxPoints);
    std::vector<Vec3> out;
    out.reserve(index.size());
    for (uint32_t i : index) out.push_back(points[i]);
    return out;
  };
  std::vector<uint32_t> fixed_index, moving_index;
  const std::vector<Vec3> fixed_queries = strided(fixed, fixed_index);
  const std::vector<Vec3> moving_queries = strided(moving, moving_index);
  const std::vector<uint8_t> fixed_near =
      HasNeighbour(VoxelHash(moving, distance), fixed_queries, Rigid3d(), distance);
  const std::vector<uint8_t> moving_near =
      HasNeighbour(fixed_hash, moving_queries, Rigid3d(), distance);
  Overlap o;
  for (size_t k = 0; k < fixed_index.size(); ++k) {
    if (!fixed_near[k]) continue;
    const uint32_t i = fixed_index[k];
    o.points.push_back(fixed[i]);
    if (i < fixed_normals.size() && fixed_normals[i].allFinite() && fixed_normals[i].norm() > 0.5)
      o.normals.push_back(fixed_normals[i]);
  }
  for (size_t k = 0; k < moving_index.size(); ++k)
    if (moving_near[k]) o.points.push_back(moving[moving_index[k]]);
  for (const Vec3& p : o.points) o.centroid += p;
  if (!o.points.empty()) o.centroid /= double(o.points.size());
  return o;
}

// Share of `moving` within `distance` of a point of `fixed_hash` (cells of `distance`).
double OverlapFractionIn(const VoxelHash& fixed_hash,
                         const Mesh& moving,
                         const Rigid3d& fixed_from_moving,
                         double distance) {
  if (moving.vertices.empty()) return 0.0;
  const std::vector<uint8_t> near =
      HasNeighbour(fixed_hash, moving.vertices, fixed_from_moving, distance);
  return double(std::count(near.begin(), near.end(), uint8_t{1})) / double(near.size());
}

// Automatic views (world frame) along the principal directions of the overlap's normals.
std::vector<ScanViewSpec> AutomaticViews(const Overlap& o, int max_views, double min_weight) {
  Mat3 scatter = Mat3::Zero();
  for (const Vec3& n : o.normals) scatter += n * n.transpose();
  const Eigen::SelfAdjointEigenSolver<Mat3> eig(scatter);
  struct Candidate {
    Vec3 towards_camera;
    double weight;
  };
  std::vector<Candidate> candidates;
  for (int k = 0; k < 3; ++k)
    for (double sign : {1.0, -1.0}) {
      const Vec3 d = sign * eig.eigenvectors().col(k);
      double w = 0;
      for (const Vec3& n : o.normals) w += std::max(0.0, n.dot(d));
      candidates.push_back({d, w});
    }
  std::sort(candidates.begin(), candidates.end(),
            [](const Candidate& a, const Candidate& b) { return a.weight > b.weight; });
  std::vector<ScanViewSpec> views;
  for (const Candidate& c : candidates) {
    if (int(views.size()) >= max_views || c.weight < min_weight * candidates.front().weight) break;
    ScanViewSpec v;
    v.direction = -c.towards_camera;  // the camera sits on the side the normals face
    v.center = o.centroid;
    views.push_back(v);
  }
  return views;
}

// The render view of a spec (world frame): framed on the overlap (or the spec's half width), near
// and far enclosing every vertex of both surfaces plus `depth_margin`, square pixels.
render::View MakeView(const ScanViewSpec& spec,
                      const Overlap& o,
                      const std::vector<Vec3>& all_world,
                      int pixels,
                      double margin,
                      double depth_margin) {
  const Vec3 z = -spec.direction.normalized();  // camera z points against the viewing direction
  int up_axis = 1;
  for (int k : {0, 2})
    if (std::abs(z[k]) < std::abs(z[up_axis])) up_axis = k;
  const Vec3 y = (Vec3::Unit(up_axis) - Vec3::Unit(up_axis).dot(z) * z).normalized();
  const Vec3 x = y.cross(z);
  Mat3 r;
  r << x.transpose(), y.transpose(), z.transpose();  // view_from_world rotation
  double half_w = spec.half_width, half_h = spec.half_width;
  Vec2 centre(x.dot(spec.center), y.dot(spec.center));
  if (!(spec.half_width > 0)) {
    Eigen::Vector2d lo = Eigen::Vector2d::Constant(INFINITY), hi = -lo;
    for (const Vec3& p : o.points) {
      const Vec2 q(x.dot(p), y.dot(p));
      lo = lo.cwiseMin(q);
      hi = hi.cwiseMax(q);
    }
    centre = 0.5 * (lo + hi);
    half_w = 0.5 * (hi.x() - lo.x()) + margin;
    half_h = 0.5 * (hi.y() - lo.y()) + margin;
  }
  double zmin = INFINITY, zmax = -INFINITY;
  for (const Vec3& p : all_world) {
    const double d = z.dot(p);
    zmin = std::min(zmin, d);
    zmax = std::max(zmax, d);
  }
  render::View view;
  const Vec3 camera_in_rotated(centre.x(), centre.y(), zmax + 2 * depth_margin);
  view.view_from_world = Rigid3d(Eigen::Quaterniond(r), -camera_in_rotated);
  view.projection = render::Projection::kOrthographic;
  const double longer = std::max(half_w, half_h);
  view.width_px = std::max(8, int(std::lround(pixels * half_w / longer)));
  view.height_px = std::max(8, int(std::lround(pixels * half_h / longer)));
  view.half_width_mm = longer * view.width_px / pixels;
  view.half_height_mm = longer * view.height_px / pixels;
  view.near_mm = depth_margin;
  view.far_mm = (zmax - zmin) + 3 * depth_margin;
  return view;
}

struct Totals {
  double sum_squared = 0;
  long overlap = 0;
  long trimmed = 0;
  long both = 0;
};

}  // namespace

void ScanRegistrationOptions::Validate() const {
  auto fail = [](const std::string& field, const std::string& why) {
    throw InvalidInputError("ScanRegistrationOptions." + field + ": " + why);
  };
  if (pixels < 16 || pixels > 8192) fail("pixels", Str(pixels, " (must be 16..8192)"));
  if (levels.empty()) fail("levels", "at least one level");
  for (const ScanLevel& l : levels) {
    if (!(l.trim_spacings > 0))
      fail("levels", Str("trim ", l.trim_spacings, " (must be > 0; infinity keeps all)"));
    if (l.max_samples < 100) fail("levels", Str(l.max_samples, " samples (must be >= 100)"));
  }
  if (gauss_newton_iterations < 1)
    fail("gauss_newton_iterations", Str(gauss_newton_iterations, " (must be >= 1)"));
  if (!(max_tilt_deg > 0 && max_tilt_deg < 90))
    fail("max_tilt_deg", Str(max_tilt_deg, " (must be in (0, 90))"));
  for (const ScanViewSpec& v : views)
    if (!v.direction.allFinite() || v.direction.norm() == 0 || !v.center.allFinite() ||
        !(v.half_width >= 0) || !std::isfinite(v.half_width))
      fail("views", "direction must be finite and non-zero, center finite, half_width >= 0");
  if (max_views < 1 || max_views > 6) fail("max_views", Str(max_views, " (must be 1..6)"));
  if (!(min_view_weight >= 0 && min_view_weight <= 1))
    fail("min_view_weight", Str(min_view_weight, " (must be in [0, 1])"));
  auto positive = [&](double v, const char* name) {
    if (!(v > 0) || !std::isfinite(v)) fail(name, Str(v, " (must be finite and > 0)"));
  };
  positive(overlap_distance_spacings, "overlap_distance_spacings");
  positive(hidden_depth_spacings, "hidden_depth_spacings");
  positive(view_margin_spacings, "view_margin_spacings");
  positive(step_rotation_deg, "step_rotation_deg");
  positive(step_translation_spacings, "step_translation_spacings");
  positive(xtol_rotation_urad, "xtol_rotation_urad");
  positive(xtol_translation_spacings, "xtol_translation_spacings");
  positive(coarse_xtol_factor, "coarse_xtol_factor");
  if (!(bound_rotation_deg > step_rotation_deg) || bound_rotation_deg > 90)
    fail("bound_rotation_deg", Str(bound_rotation_deg, " (must exceed step_rotation_deg, <= 90)"));
  if (!(bound_translation_spacings > step_translation_spacings) ||
      !std::isfinite(bound_translation_spacings))
    fail("bound_translation_spacings",
         Str(bound_translation_spacings, " (must exceed step_translation_spacings)"));
  if (!(min_overlap_ratio >= 0 && min_overlap_ratio < 1))
    fail("min_overlap_ratio", Str(min_overlap_ratio, " (must be in [0, 1))"));
  if (!(level_step_factor > 0 && level_step_factor <= 1))
    fail("level_step_factor", Str(level_step_factor, " (must be in (0, 1])"));
  if (max_evaluations_per_level < 20)
    fail("max_evaluations_per_level", Str(max_evaluations_per_level, " (must be >= 20)"));
  if (!(spacing >= 0) || !std::isfinite(spacing)) fail("spacing", Str(spacing, " (must be >= 0)"));
}

void ScanInitialGuessOptions::Validate() const {
  auto fail = [](const std::string& field, const std::string& why) {
    throw InvalidInputError("ScanInitialGuessOptions." + field + ": " + why);
  };
  for (double a : extra_angles_deg)
    if (!std::isfinite(a)) fail("extra_angles_deg", "must be finite");
  if (score_points < 20) fail("score_points", Str(score_points, " (must be >= 20)"));
  if (!(score_radius_rel > 0 && score_radius_rel < 1))
    fail("score_radius_rel", Str(score_radius_rel, " (must be in (0, 1))"));
  if (translation_iterations < 0)
    fail("translation_iterations", Str(translation_iterations, " (must be >= 0)"));
  if (refine_candidates < 1) fail("refine_candidates", Str(refine_candidates, " (must be >= 1)"));
  if (climb_candidates < 0) fail("climb_candidates", Str(climb_candidates, " (must be >= 0)"));
  for (double a : climb_steps_deg)
    if (!(a > 0) || !std::isfinite(a)) fail("climb_steps_deg", "must be finite and > 0");
  if (!(min_separation_deg >= 0)) fail("min_separation_deg", "must be >= 0");
}

double MedianEdgeLength(const Mesh& mesh) {
  std::vector<double> lengths;
  for (uint32_t t : Stride(mesh.triangles.size(), 20000)) {
    const auto& f = mesh.triangles[t];
    for (int k = 0; k < 3; ++k)
      lengths.push_back((mesh.vertices[f[k]] - mesh.vertices[f[(k + 1) % 3]]).norm());
  }
  return lengths.empty() ? 0.0 : Median(std::move(lengths));
}

double OverlapFraction(const Mesh& fixed,
                       const Mesh& moving,
                       const Rigid3d& fixed_from_moving,
                       double distance) {
  if (fixed.vertices.empty() || moving.vertices.empty() || !(distance > 0)) return 0.0;
  return OverlapFractionIn(VoxelHash(fixed.vertices, distance), moving, fixed_from_moving,
                           distance);
}

namespace {

void RequireRegistrable(const Mesh& fixed,
                        const Mesh& moving,
                        const ScanRegistrationOptions& options) {
  options.Validate();
  if (fixed.triangles.empty())
    throw InvalidInputError("RegisterScans: the fixed mesh has no triangles");
  if (moving.triangles.empty())
    throw InvalidInputError("RegisterScans: the moving mesh has no triangles");
}

// World frame: the fixed frame moved to the overlap's centroid, so the optimiser's rotations
// turn about the overlap and are not coupled to translations by a long lever arm.
struct WorldFrame {
  Rigid3d world_from_fixed, fixed_from_world;
  std::vector<Vec3> fixed_world;   // the fixed vertices in the world frame
  std::vector<Vec3> moving_world;  // the moving vertices at the initial pose, world frame
  Overlap overlap;                 // at the initial pose, world frame
};

WorldFrame MakeWorldFrame(const Mesh& fixed,
                          const VoxelHash& fixed_hash,
                          const Mesh& moving,
                          const Rigid3d& fixed_from_moving_initial,
                          double overlap_distance) {
  WorldFrame w;
  std::vector<Vec3> moving_in_fixed;
  moving_in_fixed.reserve(moving.vertices.size());
  for (const Vec3& p : moving.vertices) moving_in_fixed.push_back(fixed_from_moving_initial * p);
  w.overlap = FindOverlap(fixed.vertices, fixed_hash, VertexNormals(fixed), moving_in_fixed,
                          overlap_distance);
  if (w.overlap.points.empty() || w.overlap.normals.empty())
    throw InvalidInputError(
        Str("RegisterScans: the surfaces do not overlap at the initial pose (no "
            "vertex within ",
            overlap_distance, " of the other surface)"));
  const Vec3 centroid = w.overlap.centroid;
  w.world_from_fixed = Rigid3d(Eigen::Quaterniond::Identity(), -centroid);
  w.fixed_from_world = w.world_from_fixed.Inverse();
  w.fixed_world.reserve(fixed.vertices.size());
  for (const Vec3& p : fixed.vertices) w.fixed_world.push_back(p - centroid);
  w.moving_world = std::move(moving_in_fixed);
  for (Vec3& p : w.moving_world) p -= centroid;
  for (Vec3& p : w.overlap.points) p -= centroid;  // normals: a rotation-free frame change
  w.overlap.centroid = Vec3::Zero();
  return w;
}

// The optimiser's initial steps and search box; they shrink from level to level.
struct SearchBox {
  double step_rot, step_tr, bound_rot, bound_tr;  // rad, input unit

  void Shrink(double factor) {
    step_rot *= factor;
    step_tr *= factor;
    bound_rot = std::max(bound_rot * factor, 4 * step_rot);
    bound_tr = std::max(bound_tr * factor, 4 * step_tr);
  }
};

// Both meshes on the GPU while the depth images are rendered: released by the destructor, also
// when an exception leaves early.
struct UploadedScans {
  render::DepthRenderer& renderer;
  render::MeshHandle fixed;
  std::optional<render::MeshHandle> moving;

  UploadedScans(render::DepthRenderer& r, const Mesh& fixed_mesh, const Mesh& moving_mesh)
      : renderer(r), fixed(r.Upload(fixed_mesh)) {
    try {
      moving = r.Upload(moving_mesh);
    } catch (...) {
      r.Release(fixed);
      throw;
    }
  }
  ~UploadedScans() {
    for (const render::MeshHandle h : {fixed, *moving}) {
      try {
        renderer.Release(h);
      } catch (...) {  // a failing GL call: the other mesh is still released
      }
    }
  }
  UploadedScans(const UploadedScans&) = delete;
  UploadedScans& operator=(const UploadedScans&) = delete;
};

// The moving surface's samples: its triangles' centroids with their area-weighted normals
// (moving frame).
struct MovingSamples {
  std::vector<Vec3> points;
  std::vector<Vec3> area_normals;  // |n| = twice the triangle's area
};

MovingSamples Centroids(const Mesh& m) {
  MovingSamples s;
  s.points.reserve(m.triangles.size());
  s.area_normals.reserve(m.triangles.size());
  for (const auto& t : m.triangles) {
    const Vec3 &a = m.vertices[t[0]], &b = m.vertices[t[1]], &c = m.vertices[t[2]];
    s.points.push_back((a + b + c) / 3.0);
    s.area_normals.push_back((b - a).cross(c - a));
  }
  return s;
}

// One view (world frame) with the fixed surface's depth image in it, rendered once.
struct ScanView {
  render::View view;
  render::DepthImage fixed_depth;
  std::vector<uint32_t> visible;  // the moving samples this view sees at the initial pose
};

// The views over the overlap at the initial pose, each with its fixed depth image and the moving
// samples it sees there: within hidden_depth_spacings of the moving surface's own depth image (a
// sample farther behind it is hidden by another part of the moving surface). The result gets the
// views in the fixed frame, and the largest pixel size.
std::vector<ScanView> MakeScanViews(render::DepthRenderer& renderer,
                                    const UploadedScans& uploaded,
                                    const WorldFrame& w,
                                    const MovingSamples& samples,
                                    const Rigid3d& world_from_moving,
                                    const ScanRegistrationOptions& options,
                                    double spacing,
                                    const SearchBox& box,
                                    ScanRegistrationResult& result) {
  std::vector<ScanViewSpec> specs;
  if (options.views.empty()) {
    specs = AutomaticViews(w.overlap, options.max_views, options.min_view_weight);
  } else {
    for (ScanViewSpec v : options.views) {  // given in the fixed frame
      v.center = w.world_from_fixed * v.center;
      specs.push_back(v);
    }
  }
  std::vector<Vec3> all = w.fixed_world;
  all.insert(all.end(), w.moving_world.begin(), w.moving_world.end());
  // Depth margin: how far the search box can move the moving surface along the view.
  double radius = 0;
  for (const Vec3& p : w.moving_world) radius = std::max(radius, p.norm());
  const double depth_margin = box.bound_tr + box.bound_rot * radius + 2 * spacing;
  const double hidden_depth = options.hidden_depth_spacings * spacing;
  std::vector<ScanView> views;
  for (const ScanViewSpec& s : specs) {
    const render::View view = MakeView(s, w.overlap, all, options.pixels,
                                       options.view_margin_spacings * spacing, depth_margin);
    ScanView sv{view, renderer.Render(uploaded.fixed, w.world_from_fixed, view), {}};
    const render::DepthImage own = renderer.Render(*uploaded.moving, world_from_moving, view);
    const render::OrthographicMap to_pixels(view, world_from_moving);
    for (uint32_t i = 0; i < samples.points.size(); ++i) {
      const Vec3 q = to_pixels(samples.points[i]);  // (px, py, eye depth)
      const std::optional<double> d = own.SampleBilinear(q.x(), q.y());
      if (d && std::abs(q.z() - *d) <= hidden_depth) sv.visible.push_back(i);
    }
    views.push_back(std::move(sv));
    result.pixel_size = std::max(result.pixel_size, 2 * view.half_width_mm / view.width_px);
    ScanViewSpec in_fixed = s;
    in_fixed.center = w.fixed_from_world * s.center;
    in_fixed.direction = s.direction.normalized();
    in_fixed.half_width = std::max(view.half_width_mm, view.half_height_mm);
    result.views.push_back(in_fixed);
  }
  return views;
}

// Per view, the samples (moving frame) that a level looks up: those the view saw at the initial
// pose whose surface turns at most max_tilt_deg away from it at `world_from_moving` (either side
// of the surface: the view's majority decides which side faces it), strided so that all views
// together hold at most `max_samples`.
std::vector<std::vector<Vec3>> LevelSamples(const std::vector<ScanView>& views,
                                            const MovingSamples& samples,
                                            const Rigid3d& world_from_moving,
                                            double max_tilt_deg,
                                            int max_samples) {
  const double min_cos = std::cos(max_tilt_deg * kDeg);
  std::vector<std::vector<uint32_t>> facing(views.size());
  size_t total = 0;
  for (size_t v = 0; v < views.size(); ++v) {
    const Vec3 towards_camera =
        (views[v].view.view_from_world.rotation * world_from_moving.rotation).conjugate() *
        Vec3::UnitZ();  // in the moving frame
    double sum = 0;
    for (uint32_t i : views[v].visible) sum += samples.area_normals[i].dot(towards_camera);
    const double side = sum >= 0 ? 1.0 : -1.0;
    for (uint32_t i : views[v].visible) {
      const Vec3& n = samples.area_normals[i];
      if (side * n.dot(towards_camera) >= min_cos * n.norm()) facing[v].push_back(i);
    }
    total += facing[v].size();
  }
  const size_t stride = ThinningStride(total, size_t(max_samples));
  std::vector<std::vector<Vec3>> out(views.size());
  for (size_t v = 0; v < views.size(); ++v)
    for (size_t j = 0; j < facing[v].size(); j += stride)
      out[v].push_back(samples.points[facing[v][j]]);
  return out;
}

// The finest level's refinement: Gauss-Newton on the point-to-plane distances of the samples to
// the fixed depth images. A sample's depth difference dz, divided by the length of its gradient
// with respect to the sample's world position (1 / cos of the fixed surface's tilt from the view),
// is its distance to the fixed surface's tangent plane; samples beyond tau, or where the surface
// is tilted more than max_tilt_deg from the view (its depth image says little there), are left out
// of each iteration. Steps are small motions about the world origin (the overlap's centroid).
struct GaussNewtonReport {
  int iterations = 0;
  bool converged = false;
  std::string message;
};

GaussNewtonReport RefineByGaussNewton(const std::vector<ScanView>& views,
                                      const std::vector<std::vector<Vec3>>& samples,
                                      double tau,
                                      double xtol_rotation_rad,
                                      double xtol_translation,
                                      const ScanRegistrationOptions& options,
                                      Rigid3d& world_from_moving) {
  GaussNewtonReport report;
  const double max_gradient = 1.0 / std::cos(options.max_tilt_deg * kDeg);
  for (report.iterations = 1; report.iterations <= options.gauss_newton_iterations;
       ++report.iterations) {
    Mat6 normal = Mat6::Zero();
    Vec6 rhs = Vec6::Zero();
    long used = 0;
    for (size_t v = 0; v < views.size(); ++v) {
      const render::OrthographicMap to_pixels(views[v].view, Rigid3d());  // of world points
      const Mat3 linear = to_pixels.Linear();
      for (const Vec3& p : samples[v]) {
        const Vec3 y = world_from_moving * p;
        const Vec3 q = to_pixels(y);  // (px, py, eye depth)
        const std::optional<Vec3> d = views[v].fixed_depth.SampleBilinearWithGradient(q.x(), q.y());
        if (!d) continue;
        const Vec3 g = linear.transpose() * Vec3(-d->y(), -d->z(), 1.0);  // d(dz)/dy
        const double length = g.norm();
        const double distance = (q.z() - d->x()) / length;
        if (!(length <= max_gradient) || !(std::abs(distance) <= tau)) continue;
        Vec6 j;
        j << y.cross(g) / length, g / length;
        const double u = 1.0 - (distance / tau) * (distance / tau);  // Tukey's biweight
        normal.selfadjointView<Eigen::Lower>().rankUpdate(j, u * u);
        rhs += (u * u * distance) * j;
        ++used;
      }
    }
    if (used < 6) {
      report.message = Str("gauss-newton: only ", used, " samples on the fixed surface");
      return report;
    }
    const Eigen::LDLT<Mat6> ldlt(normal.selfadjointView<Eigen::Lower>());
    if (ldlt.info() != Eigen::Success || !(ldlt.rcond() > 1e-12)) {
      report.message = "gauss-newton: the samples do not pin the pose (singular normal equations)";
      return report;
    }
    const Vec6 step = -ldlt.solve(rhs);
    const Vec3 w = step.head<3>();
    const double angle = w.norm();
    const Rigid3d motion(angle > 0 ? Eigen::Quaterniond(Eigen::AngleAxisd(angle, w / angle))
                                   : Eigen::Quaterniond::Identity(),
                         step.tail<3>());
    world_from_moving = motion * world_from_moving;
    if (angle < xtol_rotation_rad && step.tail<3>().norm() < xtol_translation) {
      report.converged = true;
      report.message =
          Str("gauss-newton: converged in ", report.iterations, " iterations (", used, " samples)");
      return report;
    }
  }
  report.iterations = options.gauss_newton_iterations;
  report.message = Str("gauss-newton: no convergence in ", report.iterations, " iterations");
  return report;
}

// One level: minimises the penalised mean truncated square depth difference over the views from
// `world_from_moving`, which it updates. Returns the level's report.
ScanLevelReport RegisterLevel(const std::vector<ScanView>& views,
                              const MovingSamples& moving,
                              size_t k,
                              const ScanRegistrationOptions& options,
                              double spacing,
                              const SearchBox& box,
                              Rigid3d& world_from_moving) {
  const Timer level_timer;
  const bool finest = k + 1 == options.levels.size();
  ScanLevelReport report;
  const double tau = options.levels[k].trim_spacings * spacing;
  report.trim_depth = tau;
  const Rigid3d reference = world_from_moving;
  const std::vector<std::vector<Vec3>> samples =
      LevelSamples(views, moving, reference, options.max_tilt_deg, options.levels[k].max_samples);
  for (const std::vector<Vec3>& s : samples) report.samples += long(s.size());

  auto evaluate_world = [&](const Rigid3d& pose) {
    Totals t;
    for (size_t v = 0; v < views.size(); ++v) {
      const render::OrthographicMap to_pixels(views[v].view, pose);
      for (const Vec3& p : samples[v]) {
        const Vec3 q = to_pixels(p);  // (px, py, eye depth)
        const std::optional<double> fixed = views[v].fixed_depth.SampleBilinear(q.x(), q.y());
        if (!fixed) continue;
        const double dz = q.z() - *fixed;
        if (std::abs(dz) <= tau) {
          t.sum_squared += dz * dz;
          ++t.overlap;
        } else {
          ++t.trimmed;
        }
      }
    }
    t.both = t.overlap + t.trimmed;
    return t;
  };
  const Totals start = evaluate_world(reference);
  if (start.both == 0)
    throw InvalidInputError(
        "RegisterScans: no moving vertex lands on the fixed surface in any view");
  const double min_both = options.min_overlap_ratio * double(start.both);
  auto cost_of = [&](const Totals& t) {
    if (t.both == 0) return std::numeric_limits<double>::infinity();
    // (No trimmed term when nothing is trimmed: an infinite tau keeps every sample.)
    const double trimmed = t.trimmed > 0 ? tau * tau * double(t.trimmed) : 0.0;
    double c = (t.sum_squared + trimmed) / double(t.both);
    if (double(t.both) < min_both) c *= (min_both / double(t.both)) * (min_both / double(t.both));
    return c;
  };
  const auto f = [&](const Vec6& p) { return cost_of(evaluate_world(PoseFromParams(p, reference))); };

  const double xtol_factor = finest ? 1.0 : options.coarse_xtol_factor;
  const double xtol_rotation_rad = options.xtol_rotation_urad * 1e-6 * xtol_factor;
  const double xtol_translation = options.xtol_translation_spacings * spacing * xtol_factor;
  // Coarse levels (and a level that is the only one) search by BOBYQA; the finest is refined
  // by Gauss-Newton from there.
  if (!finest || k == 0) {
    OptimiserOptions o;
    o.algorithm = OptimiserAlgorithm::kBobyqa;
    // The optimiser's translation fields are named in mm/um; here they carry the input unit.
    o.initial_step_rotation_rad = box.step_rot;
    o.initial_step_translation_mm = box.step_tr;
    o.bound_rotation_rad = box.bound_rot;
    o.bound_translation_mm = box.bound_tr;
    o.xtol_rotation_urad = xtol_rotation_rad * 1e6;
    o.xtol_translation_um = xtol_translation * 1e3;
    o.max_evaluations = options.max_evaluations_per_level;
    const OptimiserResult opt = Minimise(f, Vec6::Zero(), o);
    world_from_moving = PoseFromParams(opt.x, reference);
    report.evaluations = opt.evaluations;
    report.termination = Str("bobyqa: ", opt.message);
    report.converged = IsConverged(opt.termination);
  }
  if (finest) {
    const Rigid3d searched = world_from_moving;
    const GaussNewtonReport gn = RefineByGaussNewton(views, samples, tau, xtol_rotation_rad,
                                                     xtol_translation, options, world_from_moving);
    report.evaluations += gn.iterations;
    report.termination =
        report.termination.empty() ? gn.message : report.termination + "; " + gn.message;
    report.converged = gn.converged && (k > 0 || report.converged);
    // Gauss-Newton knows no overlap penalty: a pose that lost the overlap (slid the scans
    // apart) is not taken, and the level has not converged. (It may leave BOBYQA's box: from a
    // rough candidate it often reaches the right pose beyond it.)
    if (double(evaluate_world(world_from_moving).both) < min_both) {
      world_from_moving = searched;
      report.converged = false;
      report.termination += "; its pose lost the overlap and was not taken";
    }
  }
  const Totals final_totals = evaluate_world(world_from_moving);

  report.cost = cost_of(final_totals);
  report.residual_rms = final_totals.overlap > 0
                            ? std::sqrt(final_totals.sum_squared / double(final_totals.overlap))
                            : std::numeric_limits<double>::quiet_NaN();
  report.overlap_samples = final_totals.both;
  report.trimmed_fraction =
      final_totals.both > 0 ? double(final_totals.trimmed) / double(final_totals.both) : 1.0;
  report.seconds = level_timer.Seconds();
  LogDebug("scan level ", k, ": ", report.samples, " samples in ", views.size(), " views, tau ",
           tau, ", ", report.evaluations, " evaluations, rms ", report.residual_rms, ", trimmed ",
           report.trimmed_fraction, ", overlap ", report.overlap_samples, " (start ", start.both,
           "), ", report.seconds, " s, ", report.termination);
  return report;
}

}  // namespace

ScanRegistrationResult RegisterScans(render::DepthRenderer& renderer,
                                     const Mesh& fixed,
                                     const Mesh& moving,
                                     const Rigid3d& fixed_from_moving_initial,
                                     const ScanRegistrationOptions& options) {
  RequireRegistrable(fixed, moving, options);
  const Timer total;
  ScanRegistrationResult result;
  const double spacing = options.spacing > 0 ? options.spacing : MedianEdgeLength(fixed);
  if (!(spacing > 0) || !std::isfinite(spacing))
    throw InvalidInputError(Str("RegisterScans: the fixed mesh's median edge is ", spacing,
                                " (degenerate triangles); give options.spacing"));
  result.spacing = spacing;
  const double overlap_distance = options.overlap_distance_spacings * spacing;
  const VoxelHash fixed_hash(fixed.vertices, overlap_distance);
  const WorldFrame w =
      MakeWorldFrame(fixed, fixed_hash, moving, fixed_from_moving_initial, overlap_distance);
  Rigid3d world_from_moving = w.world_from_fixed * fixed_from_moving_initial;
  SearchBox box{options.step_rotation_deg * kDeg, options.step_translation_spacings * spacing,
                options.bound_rotation_deg * kDeg, options.bound_translation_spacings * spacing};
  const MovingSamples samples = Centroids(moving);
  std::vector<ScanView> views;
  {
    const UploadedScans uploaded(renderer, fixed, moving);
    views = MakeScanViews(renderer, uploaded, w, samples, world_from_moving, options, spacing, box,
                          result);
  }
  for (size_t k = 0; k < options.levels.size(); ++k) {
    ScanLevelReport level =
        RegisterLevel(views, samples, k, options, spacing, box, world_from_moving);
    level.fixed_from_moving = w.fixed_from_world * world_from_moving;
    result.evaluations += level.evaluations;
    result.levels.push_back(std::move(level));
    box.Shrink(options.level_step_factor);
  }
  result.fixed_from_moving = w.fixed_from_world * world_from_moving;
  result.converged = result.levels.back().converged;
  result.termination = result.levels.back().termination;
  result.residual_rms = result.levels.back().residual_rms;
  result.trimmed_fraction = result.levels.back().trimmed_fraction;
  result.overlap_fraction =
      OverlapFractionIn(fixed_hash, moving, result.fixed_from_moving, overlap_distance);
  result.seconds = total.Seconds();
  return result;
}

namespace {

struct Principal {
  Vec3 centroid = Vec3::Zero();
  Mat3 axes = Mat3::Identity();  // columns, ascending variance, right-handed
};

Principal PrincipalAxes(const std::vector<Vec3>& points) {
  Principal p;
  for (const Vec3& x : points) p.centroid += x;
  p.centroid /= double(std::max<size_t>(1, points.size()));
  Mat3 cov = Mat3::Zero();
  for (const Vec3& x : points) cov += (x - p.centroid) * (x - p.centroid).transpose();
  const Eigen::SelfAdjointEigenSolver<Mat3> eig(cov);
  p.axes = eig.eigenvectors();
  if (p.axes.determinant() < 0) p.axes.col(0) *= -1;
  return p;
}

struct Scored {
  Rigid3d fixed_from_moving;
  double score = 0;
};

void SortByScore(std::vector<Scored>& scored) {
  std::stable_sort(scored.begin(), scored.end(),
                   [](const Scored& a, const Scored& b) { return a.score > b.score; });
}

// Scores a pose by the share of moving samples that land near a fixed sample with a compatible
// normal. Scans are oriented towards their scanners: a match counts only where the normals agree
// within 60 deg, which rules out poses that lay one scan upside down onto the other.
class ScanMatcher {
 public:
  ScanMatcher(const Mesh& fixed,
              const Mesh& moving,
              double radius,
              const ScanInitialGuessOptions& options)
      : radius_(radius), iterations_(options.translation_iterations) {
    const std::vector<Vec3> fixed_normals = VertexNormals(fixed);
    const std::vector<Vec3> moving_normals = VertexNormals(moving);
    for (uint32_t i : Stride(fixed.vertices.size(), 8000)) {
      fixed_sample_.push_back(fixed.vertices[i]);
      fixed_sample_normals_.push_back(fixed_normals[i]);
    }
    for (uint32_t i : Stride(moving.vertices.size(), size_t(options.score_points))) {
      moving_sample_.push_back(moving.vertices[i]);
      moving_sample_normals_.push_back(moving_normals[i]);
    }
    for (uint32_t i : Stride(fixed.vertices.size(), 2000)) {  // sparser: the wide radius sees more
      coarse_sample_.push_back(fixed.vertices[i]);
      coarse_normals_.push_back(fixed_normals[i]);
    }
    coarse_hash_ = std::make_unique<VoxelHash>(coarse_sample_, 4 * radius);
    fine_hash_ = std::make_unique<VoxelHash>(fixed_sample_, radius);
  }
  // The hashes refer to the samples: the matcher stays where it was built.
  ScanMatcher(const ScanMatcher&) = delete;
  ScanMatcher& operator=(const ScanMatcher&) = delete;

  double Score(const Rigid3d& pose) const {
    int inliers = 0;
    for (size_t i = 0; i < moving_sample_.size(); ++i) {
      const int64_t j = fine_hash_->Nearest(pose * moving_sample_[i], radius_);
      if (j >= 0 &&
          fixed_sample_normals_[size_t(j)].dot(pose.rotation * moving_sample_normals_[i]) > 0.5)
        ++inliers;
    }
    return double(inliers) / double(moving_sample_.size());
  }

  // Shift onto the matches: the mean offset to the nearest compatible fixed sample, within a
  // radius shrinking from 4 to 1 times the score radius.
  Scored Settle(Rigid3d pose) const {
    for (int it = 0; it < iterations_; ++it) {
      const double rr = radius_ * (4.0 - 3.0 * it / std::max(1, iterations_ - 1));
      Vec3 shift = Vec3::Zero();
      int n = 0;
      for (size_t i = 0; i < moving_sample_.size(); ++i) {
        const Vec3 q = pose * moving_sample_[i];
        const int64_t j = coarse_hash_->Nearest(q, rr);
        if (j < 0 ||
            coarse_normals_[size_t(j)].dot(pose.rotation * moving_sample_normals_[i]) <= 0.5)
          continue;
        shift += coarse_sample_[size_t(j)] - q;
        ++n;
      }
      if (n == 0) break;
      pose.translation += shift / n;
    }
    return Scored{pose, Score(pose)};
  }

 private:
  double radius_;
  int iterations_;
  std::vector<Vec3> fixed_sample_, fixed_sample_normals_, moving_sample_, moving_sample_normals_;
  std::vector<Vec3> coarse_sample_, coarse_normals_;
  std::unique_ptr<VoxelHash> coarse_hash_, fine_hash_;
};

// Every pairing of the principal axes (right-handed sign flips), each also turned by the extra
// angles about the fixed axes, settled and scored.
std::vector<Scored> AxisPairings(const Principal& pf, const Principal& pm,
                                 const ScanInitialGuessOptions& options,
                                 const ScanMatcher& matcher) {
  std::vector<Mat3> bases = {Mat3::Identity()};
  for (int s = 0; s < 8; ++s) {
    const Vec3 signs(s & 1 ? -1 : 1, s & 2 ? -1 : 1, s & 4 ? -1 : 1);
    const Mat3 r = pf.axes * signs.asDiagonal() * pm.axes.transpose();
    if (r.determinant() > 0) bases.push_back(r);
  }
  std::vector<Scored> scored;
  for (const Mat3& base : bases) {
    std::vector<Mat3> rotations = {base};
    for (int a = 0; a < 3; ++a)
      for (double angle : options.extra_angles_deg)
        rotations.push_back(Eigen::AngleAxisd(angle * kDeg, pf.axes.col(a)).toRotationMatrix() *
                            base);
    for (const Mat3& r : rotations)
      scored.push_back(
          matcher.Settle(Rigid3d(Eigen::Quaterniond(r), pf.centroid - r * pm.centroid)));
  }
  return scored;
}

// Hill-climb the best: turns about the fixed principal axes through the moving centroid, in
// shrinking steps, kept while the score improves. The scan grid is coarse; this closes the gap.
// Returns the number of poses scored.
int HillClimb(std::vector<Scored>& scored, const Principal& pf, const Principal& pm,
              const ScanInitialGuessOptions& options, const ScanMatcher& matcher) {
  int trials = 0;
  const size_t climbers = std::min(scored.size(), size_t(options.climb_candidates));
  for (size_t c = 0; c < climbers; ++c) {
    Scored best = scored[c];
    for (double step : options.climb_steps_deg) {
      bool improved = true;
      for (int round = 0; improved && round < 6; ++round) {
        improved = false;
        const Vec3 centre = best.fixed_from_moving * pm.centroid;
        for (int a = 0; a < 3; ++a)
          for (double sign : {1.0, -1.0}) {
            const Eigen::Quaterniond q(Eigen::AngleAxisd(sign * step * kDeg, pf.axes.col(a)));
            const Rigid3d turn(q, centre - q * centre);
            const Scored trial = matcher.Settle(turn * best.fixed_from_moving);
            ++trials;
            if (trial.score > best.score) best = trial, improved = true;
          }
      }
    }
    scored[c] = best;
  }
  return trials;
}

// The best-scored poses that differ by at least the minimum separation, at most
// options.refine_candidates of them.
std::vector<Rigid3d> DistinctBest(const std::vector<Scored>& sorted,
                                  const ScanInitialGuessOptions& options) {
  std::vector<Rigid3d> chosen;
  for (const Scored& s : sorted) {
    if (int(chosen.size()) >= options.refine_candidates || s.score <= 0) break;
    bool distinct = true;
    for (const Rigid3d& c : chosen)
      if (RotationAngleRad(c.Inverse() * s.fixed_from_moving) < options.min_separation_deg * kDeg)
        distinct = false;
    if (distinct) chosen.push_back(s.fixed_from_moving);
  }
  if (chosen.empty())
    throw InvalidInputError("GuessScanPose: no candidate pose brings the scans into contact");
  return chosen;
}

// Each candidate through the coarse levels (all but the finest) with a doubled search box; the
// best score after refinement wins.
void RefineCandidates(render::DepthRenderer& renderer,
                      const Mesh& fixed,
                      const Mesh& moving,
                      const ScanRegistrationOptions& registration,
                      const std::vector<Rigid3d>& chosen,
                      const ScanMatcher& matcher,
                      ScanInitialGuessResult& result) {
  ScanRegistrationOptions coarse = registration;
  coarse.levels.resize(std::max<size_t>(1, registration.levels.size() - 1));
  coarse.bound_rotation_deg = std::min(90.0, 2 * registration.bound_rotation_deg);
  coarse.bound_translation_spacings = 2 * registration.bound_translation_spacings;
  coarse.step_rotation_deg = 2 * registration.step_rotation_deg;
  result.best_score = -1;
  for (const Rigid3d& start : chosen) {
    try {
      const ScanRegistrationResult r = RegisterScans(renderer, fixed, moving, start, coarse);
      result.evaluations += r.evaluations;
      ++result.candidates_refined;
      const double score = matcher.Score(r.fixed_from_moving);
      LogInfo("automatic initial guess: candidate ", result.candidates_refined, " of ", chosen.size(),
              " refined: overlap ", score, " (residual RMS ", r.residual_rms, ", ", r.evaluations,
              " evaluations)");
      if (score > result.best_score) {
        result.best_score = score;
        result.fixed_from_moving = r.fixed_from_moving;
      }
    } catch (const InvalidInputError& e) {
      LogDebug("scan initial guess: candidate dropped: ", e.what());
    }
  }
  if (result.best_score < 0)
    throw InvalidInputError("GuessScanPose: no candidate pose could be refined");
}

}  // namespace

ScanInitialGuessResult GuessScanPose(render::DepthRenderer& renderer,
                                     const Mesh& fixed,
                                     const Mesh& moving,
                                     const ScanRegistrationOptions& registration,
                                     const ScanInitialGuessOptions& options) {
  options.Validate();
  registration.Validate();
  if (moving.vertices.empty() || fixed.vertices.empty())
    throw InvalidInputError("GuessScanPose: empty mesh");
  const Timer timer;
  ScanInitialGuessResult result;
  const Principal pf = PrincipalAxes(fixed.vertices);
  const Principal pm = PrincipalAxes(moving.vertices);
  const double radius = options.score_radius_rel * fixed.Bounds().Diagonal();
  const ScanMatcher matcher(fixed, moving, radius, options);

  std::vector<Scored> scored = AxisPairings(pf, pm, options, matcher);
  SortByScore(scored);
  result.candidates_scored += HillClimb(scored, pf, pm, options, matcher);
  result.candidates_scored += int(scored.size());
  SortByScore(scored);
  const std::vector<Rigid3d> chosen = DistinctBest(scored, options);
  RefineCandidates(renderer, fixed, moving, registration, chosen, matcher, result);
  result.seconds = timer.Seconds();
  return result;
}

}  // namespace lensqc::registration
