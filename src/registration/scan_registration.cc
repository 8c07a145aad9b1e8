#include "registration/scan_registration.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <unordered_map>

#include "core/errors.h"
#include "core/log.h"
#include "core/statistics.h"
#include "core/timer.h"
#include "registration/pose_params.h"
#include "render/depth_renderer.h"
#include "render/view.h"

namespace lensqc::registration {
namespace {

constexpr double kDeg = M_PI / 180.0;

// Points bucketed in cubic cells of side `cell`: "is there a point within r <= cell" looks at the
// 27 cells around the query only.
class VoxelHash {
 public:
  VoxelHash(const std::vector<Vec3>& points, double cell) : points_(points), cell_(cell) {
    for (uint32_t i = 0; i < points.size(); ++i) cells_[Key(Cell(points[i]))].push_back(i);
  }
  // Index of the nearest point within `r` (<= cell), or -1.
  int64_t Nearest(const Vec3& q, double r) const {
    const Eigen::Vector3i c = Cell(q);
    double best = r * r;
    int64_t found = -1;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const auto it = cells_.find(Key(c + Eigen::Vector3i(dx, dy, dz)));
          if (it == cells_.end()) continue;
          for (uint32_t i : it->second) {
            const double d2 = (points_[i] - q).squaredNorm();
            if (d2 <= best) best = d2, found = i;
          }
        }
    return found;
  }

 private:
  Eigen::Vector3i Cell(const Vec3& p) const {
    return Eigen::Vector3i(int(std::floor(p.x() / cell_)), int(std::floor(p.y() / cell_)),
                           int(std::floor(p.z() / cell_)));
  }
  static int64_t Key(const Eigen::Vector3i& c) {
    return (int64_t(c.x() & 0x1FFFFF) << 42) | (int64_t(c.y() & 0x1FFFFF) << 21) |
           int64_t(c.z() & 0x1FFFFF);
  }
  const std::vector<Vec3>& points_;
  double cell_;
  std::unordered_map<int64_t, std::vector<uint32_t>> cells_;
};

// At most `n` points of `v`, evenly strided.
std::vector<uint32_t> Stride(size_t size, size_t n) {
  std::vector<uint32_t> idx;
  const size_t step = std::max<size_t>(1, size / std::max<size_t>(1, n));
  for (size_t i = 0; i < size; i += step) idx.push_back(uint32_t(i));
  return idx;
}

std::vector<Vec3> VertexNormals(const Mesh& m) {
  Mesh copy;
  copy.vertices = m.vertices;
  copy.triangles = m.triangles;
  copy.ComputeVertexNormals();
  return copy.normals;
}

// The overlap of the two surfaces in the world frame: vertices of each within `distance` of the
// other, with their normals (fixed's normals as the fixed scan oriented them).
struct Overlap {
  std::vector<Vec3> points;   // both sides, world frame
  std::vector<Vec3> normals;  // unit, world frame (fixed side only: moving's would double-count)
  Vec3 centroid = Vec3::Zero();
};

Overlap FindOverlap(const std::vector<Vec3>& fixed_world,
                    const std::vector<Vec3>& fixed_normals,
                    const std::vector<Vec3>& moving_world,
                    double distance) {
  Overlap o;
  constexpr size_t kMaxPoints = 20000;
  const VoxelHash moving_hash(moving_world, distance);
  for (uint32_t i : Stride(fixed_world.size(), kMaxPoints))
    if (moving_hash.Nearest(fixed_world[i], distance) >= 0) {
      o.points.push_back(fixed_world[i]);
      if (i < fixed_normals.size() && fixed_normals[i].allFinite() && fixed_normals[i].norm() > 0.5)
        o.normals.push_back(fixed_normals[i]);
    }
  const VoxelHash fixed_hash(fixed_world, distance);
  for (uint32_t i : Stride(moving_world.size(), kMaxPoints))
    if (fixed_hash.Nearest(moving_world[i], distance) >= 0) o.points.push_back(moving_world[i]);
  for (const Vec3& p : o.points) o.centroid += p;
  if (!o.points.empty()) o.centroid /= double(o.points.size());
  return o;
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
  if (pixels.empty()) fail("pixels", "at least one level");
  for (int p : pixels)
    if (p < 16 || p > 8192) fail("pixels", Str(p, " (must be 16..8192)"));
  if (trim_spacings.size() != pixels.size())
    fail("trim_spacings", Str(trim_spacings.size(), " values for ", pixels.size(), " levels"));
  for (double t : trim_spacings)
    if (!(t > 0)) fail("trim_spacings", Str(t, " (must be > 0; infinity keeps all)"));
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
  const VoxelHash hash(fixed.vertices, distance);
  size_t near = 0;
  for (const Vec3& p : moving.vertices)
    if (hash.Nearest(fixed_from_moving * p, distance) >= 0) ++near;
  return double(near) / double(moving.vertices.size());
}

namespace {

void RequireRegistrable(const Mesh& fixed,
                        const std::vector<Mesh>& moving_levels,
                        const ScanRegistrationOptions& options) {
  options.Validate();
  if (moving_levels.size() != options.pixels.size())
    throw InvalidInputError(Str("RegisterScans: ", moving_levels.size(), " moving levels but ",
                                options.pixels.size(), " viewport sizes (options.pixels)"));
  if (fixed.triangles.empty())
    throw InvalidInputError("RegisterScans: the fixed mesh has no triangles");
  for (const Mesh& m : moving_levels)
    if (m.triangles.empty())
      throw InvalidInputError("RegisterScans: a moving level of detail has no triangles");
}

// World frame: the fixed frame moved to the overlap's centroid, so the optimiser's rotations
// turn about the overlap and are not coupled to translations by a long lever arm.
struct WorldFrame {
  Rigid3d world_from_fixed, fixed_from_world;
  std::vector<Vec3> fixed_world;    // the fixed vertices in the world frame
  std::vector<Vec3> fixed_normals;  // the fixed vertex normals (a rotation-free frame change)
};

WorldFrame MakeWorldFrame(const Mesh& fixed,
                          const Mesh& finest,
                          const Rigid3d& fixed_from_moving_initial,
                          double overlap_distance) {
  WorldFrame w;
  w.fixed_normals = VertexNormals(fixed);
  std::vector<Vec3> moving_in_fixed;
  moving_in_fixed.reserve(finest.vertices.size());
  for (const Vec3& p : finest.vertices) moving_in_fixed.push_back(fixed_from_moving_initial * p);
  const Overlap initial_overlap =
      FindOverlap(fixed.vertices, w.fixed_normals, moving_in_fixed, overlap_distance);
  if (initial_overlap.points.empty() || initial_overlap.normals.empty())
    throw InvalidInputError(
        Str("RegisterScans: the surfaces do not overlap at the initial pose (no "
            "vertex within ",
            overlap_distance, " of the other surface)"));
  w.world_from_fixed = Rigid3d(Eigen::Quaterniond::Identity(), -initial_overlap.centroid);
  w.fixed_from_world = w.world_from_fixed.Inverse();
  w.fixed_world.reserve(fixed.vertices.size());
  for (const Vec3& p : fixed.vertices) w.fixed_world.push_back(w.world_from_fixed * p);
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

// The meshes on the GPU for the whole registration: Release() at the end, and released by the
// destructor too when an exception leaves the registration early.
struct UploadedScans {
  render::DepthRenderer& renderer;
  render::MeshHandle fixed;
  std::vector<render::MeshHandle> moving;
  bool released = false;

  UploadedScans(render::DepthRenderer& r, const Mesh& fixed_mesh, const std::vector<Mesh>& levels)
      : renderer(r), fixed(r.Upload(fixed_mesh)) {
    try {
      for (const Mesh& m : levels) moving.push_back(r.Upload(m));
    } catch (...) {
      Release();
      throw;
    }
  }
  ~UploadedScans() {
    try {
      Release();
    } catch (...) {  // already unwinding from the registration's own error
    }
  }
  UploadedScans(const UploadedScans&) = delete;
  UploadedScans& operator=(const UploadedScans&) = delete;

  void Release() {
    if (released) return;
    released = true;
    renderer.Release(fixed);
    for (const render::MeshHandle h : moving) renderer.Release(h);
  }
};

// The render views of one level (world frame) over the current overlap; the level report gets
// them in the fixed frame and the largest pixel size.
std::vector<render::View> LevelViews(const WorldFrame& w,
                                     const std::vector<Vec3>& moving_world,
                                     const ScanRegistrationOptions& options,
                                     int pixels,
                                     double spacing,
                                     double overlap_distance,
                                     const SearchBox& box,
                                     ScanLevelReport& report) {
  const Overlap overlap =
      FindOverlap(w.fixed_world, w.fixed_normals, moving_world, overlap_distance);
  if (overlap.points.empty() || overlap.normals.empty())
    throw InvalidInputError("RegisterScans: the surfaces lost their overlap between levels");
  std::vector<ScanViewSpec> specs;
  if (options.views.empty()) {
    specs = AutomaticViews(overlap, options.max_views, options.min_view_weight);
  } else {
    for (ScanViewSpec v : options.views) {  // given in the fixed frame
      v.center = w.world_from_fixed * v.center;
      specs.push_back(v);
    }
  }
  std::vector<Vec3> all = w.fixed_world;
  all.insert(all.end(), moving_world.begin(), moving_world.end());
  // Depth margin: how far the search box can move the moving surface along the view.
  double radius = 0;
  for (const Vec3& p : moving_world) radius = std::max(radius, p.norm());
  const double depth_margin = box.bound_tr + box.bound_rot * radius + 2 * spacing;
  std::vector<render::View> views;
  for (const ScanViewSpec& s : specs) {
    views.push_back(MakeView(s, overlap, all, pixels, options.view_margin_spacings * spacing,
                             depth_margin));
    report.pixel_size =
        std::max(report.pixel_size, 2 * views.back().half_width_mm / views.back().width_px);
    ScanViewSpec in_fixed = s;
    in_fixed.center = w.fixed_from_world * s.center;
    in_fixed.direction = s.direction.normalized();
    in_fixed.half_width = std::max(views.back().half_width_mm, views.back().half_height_mm);
    report.views.push_back(in_fixed);
  }
  return views;
}

// One level: minimises the penalised mean truncated square depth difference over the level's
// views from `world_from_moving`, which it updates. Returns the level's report.
ScanLevelReport RegisterLevel(render::DepthRenderer& renderer,
                              const UploadedScans& uploaded,
                              const WorldFrame& w,
                              const std::vector<Mesh>& moving_levels,
                              size_t k,
                              const ScanRegistrationOptions& options,
                              double spacing,
                              double overlap_distance,
                              const SearchBox& box,
                              Rigid3d& world_from_moving) {
  const Timer level_timer;
  const Mesh& finest = moving_levels.back();
  ScanLevelReport report;
  report.triangles = moving_levels[k].NumTriangles();
  report.pixels = options.pixels[k];
  const double tau = options.trim_spacings[k] * spacing;
  report.trim_depth = tau;

  std::vector<Vec3> moving_world;
  moving_world.reserve(finest.vertices.size());
  for (const Vec3& p : finest.vertices) moving_world.push_back(world_from_moving * p);
  const std::vector<render::View> views = LevelViews(
      w, moving_world, options, options.pixels[k], spacing, overlap_distance, box, report);

  const Rigid3d reference = world_from_moving;
  // The fixed surface sits at world_from_fixed in every view: Compare renders its depth image
  // once per (mesh, pose, view) and reuses it for the whole level.
  auto evaluate_world = [&](const Rigid3d& pose) {
    Totals t;
    for (const render::View& v : views) {
      const render::DepthComparison c = renderer.Compare(uploaded.fixed, w.world_from_fixed,
                                                         uploaded.moving[k], pose, v, tau);
      t.sum_squared += c.sum_squared_mm2;
      t.overlap += long(c.overlap_count);
      t.trimmed += long(c.trimmed_count);
    }
    t.both = t.overlap + t.trimmed;
    return t;
  };
  const Totals start = evaluate_world(reference);
  if (start.both == 0)
    throw InvalidInputError("RegisterScans: no pixel is covered by both surfaces in any view");
  const double min_both = options.min_overlap_ratio * double(start.both);
  auto cost_of = [&](const Totals& t) {
    if (t.both == 0) return std::numeric_limits<double>::infinity();
    double c = (t.sum_squared + tau * tau * double(t.trimmed)) / double(t.both);
    if (double(t.both) < min_both) c *= (min_both / double(t.both)) * (min_both / double(t.both));
    return c;
  };
  const auto f = [&](const Vec6& p) { return cost_of(evaluate_world(PoseFromParams(p, reference))); };

  OptimiserOptions o;
  o.algorithm = OptimiserAlgorithm::kBobyqa;
  // The optimiser's translation fields are named in mm/um; here they carry the input unit.
  o.initial_step_rotation_rad = box.step_rot;
  o.initial_step_translation_mm = box.step_tr;
  o.bound_rotation_rad = box.bound_rot;
  o.bound_translation_mm = box.bound_tr;
  const double xtol_factor = k + 1 < moving_levels.size() ? options.coarse_xtol_factor : 1.0;
  o.xtol_rotation_urad = options.xtol_rotation_urad * xtol_factor;
  o.xtol_translation_um = options.xtol_translation_spacings * spacing * 1e3 * xtol_factor;
  o.max_evaluations = options.max_evaluations_per_level;
  const OptimiserResult opt = Minimise(f, Vec6::Zero(), o);
  world_from_moving = PoseFromParams(opt.x, reference);
  const Totals final_totals = evaluate_world(world_from_moving);

  report.evaluations = opt.evaluations;
  report.cost = cost_of(final_totals);
  report.residual_rms = final_totals.overlap > 0
                            ? std::sqrt(final_totals.sum_squared / double(final_totals.overlap))
                            : std::numeric_limits<double>::quiet_NaN();
  report.overlap_pixels = final_totals.both;
  report.trimmed_fraction =
      final_totals.both > 0 ? double(final_totals.trimmed) / double(final_totals.both) : 1.0;
  report.termination = Str("bobyqa: ", opt.message);
  report.converged = IsConverged(opt.termination);
  report.fixed_from_moving = w.fixed_from_world * world_from_moving;
  report.seconds = level_timer.Seconds();
  LogDebug("scan level ", k, ": ", report.triangles, " triangles, ", views.size(), " views, ",
           report.pixels, " px (", report.pixel_size, " per px), tau ", tau, ", ",
           report.evaluations, " evaluations, rms ", report.residual_rms, ", trimmed ",
           report.trimmed_fraction, ", overlap px ", report.overlap_pixels, " (start ", start.both,
           "), ", report.seconds, " s, ", report.termination);
  return report;
}

}  // namespace

ScanRegistrationResult RegisterScans(render::DepthRenderer& renderer,
                                     const Mesh& fixed,
                                     const std::vector<Mesh>& moving_levels,
                                     const Rigid3d& fixed_from_moving_initial,
                                     const ScanRegistrationOptions& options) {
  RequireRegistrable(fixed, moving_levels, options);
  const Timer total;
  ScanRegistrationResult result;
  const double spacing = options.spacing > 0 ? options.spacing : MedianEdgeLength(fixed);
  result.spacing = spacing;
  const double overlap_distance = options.overlap_distance_spacings * spacing;
  const Mesh& finest = moving_levels.back();
  const WorldFrame w = MakeWorldFrame(fixed, finest, fixed_from_moving_initial, overlap_distance);

  UploadedScans uploaded(renderer, fixed, moving_levels);
  Rigid3d world_from_moving = w.world_from_fixed * fixed_from_moving_initial;
  SearchBox box{options.step_rotation_deg * kDeg, options.step_translation_spacings * spacing,
                options.bound_rotation_deg * kDeg, options.bound_translation_spacings * spacing};
  for (size_t k = 0; k < moving_levels.size(); ++k) {
    result.levels.push_back(RegisterLevel(renderer, uploaded, w, moving_levels, k, options,
                                          spacing, overlap_distance, box, world_from_moving));
    result.evaluations += result.levels.back().evaluations;
    box.Shrink(options.level_step_factor);
  }
  uploaded.Release();
  result.fixed_from_moving = w.fixed_from_world * world_from_moving;
  result.converged = result.levels.back().converged;
  result.termination = result.levels.back().termination;
  result.residual_rms = result.levels.back().residual_rms;
  result.trimmed_fraction = result.levels.back().trimmed_fraction;
  result.overlap_fraction =
      OverlapFraction(fixed, finest, result.fixed_from_moving, overlap_distance);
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
  ScanMatcher(const Mesh& fixed, const Mesh& finest, double radius,
              const ScanInitialGuessOptions& options)
      : radius_(radius), iterations_(options.translation_iterations) {
    const std::vector<Vec3> fixed_normals = VertexNormals(fixed);
    const std::vector<Vec3> moving_normals = VertexNormals(finest);
    for (uint32_t i : Stride(fixed.vertices.size(), 8000)) {
      fixed_sample_.push_back(fixed.vertices[i]);
      fixed_sample_normals_.push_back(fixed_normals[i]);
    }
    for (uint32_t i : Stride(finest.vertices.size(), size_t(options.score_points))) {
      moving_sample_.push_back(finest.vertices[i]);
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
void RefineCandidates(render::DepthRenderer& renderer, const Mesh& fixed,
                      const std::vector<Mesh>& moving_levels,
                      const ScanRegistrationOptions& registration,
                      const std::vector<Rigid3d>& chosen, const ScanMatcher& matcher,
                      ScanInitialGuessResult& result) {
  ScanRegistrationOptions coarse = registration;
  const size_t levels = std::max<size_t>(1, moving_levels.size() - 1);
  coarse.pixels.resize(levels);
  coarse.trim_spacings.resize(levels);
  coarse.bound_rotation_deg = std::min(90.0, 2 * registration.bound_rotation_deg);
  coarse.bound_translation_spacings = 2 * registration.bound_translation_spacings;
  coarse.step_rotation_deg = 2 * registration.step_rotation_deg;
  const std::vector<Mesh> coarse_levels(moving_levels.begin(),
                                        moving_levels.begin() + long(levels));
  result.best_score = -1;
  for (const Rigid3d& start : chosen) {
    try {
      const ScanRegistrationResult r = RegisterScans(renderer, fixed, coarse_levels, start, coarse);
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
                                     const std::vector<Mesh>& moving_levels,
                                     const ScanRegistrationOptions& registration,
                                     const ScanInitialGuessOptions& options) {
  options.Validate();
  registration.Validate();
  if (moving_levels.empty() || moving_levels.back().vertices.empty() || fixed.vertices.empty())
    throw InvalidInputError("GuessScanPose: empty mesh");
  const Timer timer;
  ScanInitialGuessResult result;
  const Mesh& finest = moving_levels.back();
  const Principal pf = PrincipalAxes(fixed.vertices);
  const Principal pm = PrincipalAxes(finest.vertices);
  const double radius = options.score_radius_rel * fixed.Bounds().Diagonal();
  const ScanMatcher matcher(fixed, finest, radius, options);

  std::vector<Scored> scored = AxisPairings(pf, pm, options, matcher);
  SortByScore(scored);
  result.candidates_scored += HillClimb(scored, pf, pm, options, matcher);
  result.candidates_scored += int(scored.size());
  SortByScore(scored);
  const std::vector<Rigid3d> chosen = DistinctBest(scored, options);
  RefineCandidates(renderer, fixed, moving_levels, registration, chosen, matcher, result);
  result.seconds = timer.Seconds();
  return result;
}

}  // namespace lensqc::registration
