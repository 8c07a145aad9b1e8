// The one translation unit with CGAL's 2D Delaunay triangulation.
#include "metrology/triangulate.h"

#include <CGAL/Delaunay_triangulation_2.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Triangulation_face_base_with_info_2.h>
#include <CGAL/Triangulation_vertex_base_with_info_2.h>

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"
#include "metrology/neighbors.h"

namespace lensqc::metrology {
namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Vb = CGAL::Triangulation_vertex_base_with_info_2<uint32_t, K>;
using Fb = CGAL::Triangulation_face_base_with_info_2<int64_t, K>;
using Tds = CGAL::Triangulation_data_structure_2<Vb, Fb>;
using Delaunay = CGAL::Delaunay_triangulation_2<K, Tds>;

double Median(std::vector<double>& v) {
  const auto mid = v.begin() + static_cast<long>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace

void TriangulationOptions::Validate() const {
  if (!(max_edge_factor > 1.0) || !std::isfinite(max_edge_factor))
    throw InvalidInputError(
        Str("TriangulationOptions.max_edge_factor must be > 1, got ", max_edge_factor));
  if (!(max_boundary_angle_deg > 90.0 && max_boundary_angle_deg <= 180.0))
    throw InvalidInputError(
        Str("TriangulationOptions.max_boundary_angle_deg must be in (90, 180], got ",
            max_boundary_angle_deg));
}

Mesh Triangulate(const PointSet& set,
                 const TriangulationOptions& options,
                 TriangulationReport* report_out) {
  options.Validate();
  const Timer timer;
  TriangulationReport report;
  const std::vector<Vec3>& pts = set.points;
  const size_t n = pts.size();
  report.num_points = n;
  const std::string what = set.source_path.empty() ? "Triangulate" : set.source_path;
  if (n < 3) throw InvalidInputError(Str(what, ": need at least 3 points to triangulate, got ", n));
  if (n > std::numeric_limits<uint32_t>::max())
    throw InvalidInputError(Str(what, ": too many points for 32-bit indices"));
  for (size_t i = 0; i < n; ++i)
    if (!pts[i].allFinite()) throw InvalidInputError(Str(what, ": point ", i, " is not finite"));

  // Best-fit plane by PCA (two passes: centre first, for precision far from the origin).
  Vec3 centroid = Vec3::Zero();
  for (const Vec3& p : pts) centroid += p;
  centroid /= static_cast<double>(n);
  Mat3 cov = Mat3::Zero();
  for (const Vec3& p : pts) {
    const Vec3 d = p - centroid;
    cov += d * d.transpose();
  }
  cov /= static_cast<double>(n);
  const Eigen::SelfAdjointEigenSolver<Mat3> eig(cov);
  const Vec3 lambda = eig.eigenvalues().cwiseMax(0.0);  // ascending
  if (std::sqrt(lambda[2]) < 1e-9)
    throw InvalidInputError(Str(what, ": all ", n, " points coincide; nothing to triangulate"));
  if (std::sqrt(lambda[1]) < 1e-9 * std::sqrt(lambda[2]))
    throw InvalidInputError(
        Str(what, ": all ", n, " points lie on a line; nothing to triangulate"));
  Vec3 normal = eig.eigenvectors().col(0).normalized();
  if (normal.z() < 0) normal = -normal;
  const Vec3 e1 = eig.eigenvectors().col(2).normalized();
  const Vec3 e2 = normal.cross(e1);  // (e1, e2, normal) right-handed: CCW in 2D = CCW from +normal
  report.plane_origin = centroid;
  report.plane_normal = normal;

  std::vector<std::pair<K::Point_2, uint32_t>> planar;
  planar.reserve(n);
  for (size_t i = 0; i < n; ++i) {
    const Vec3 d = pts[i] - centroid;
    planar.emplace_back(K::Point_2(d.dot(e1), d.dot(e2)), static_cast<uint32_t>(i));
  }
  Delaunay dt;
  dt.insert(planar.begin(), planar.end());  // spatially sorted insertion
  if (dt.dimension() < 2)
    throw InvalidInputError(Str(what, ": all points lie on a line in the best-fit plane"));
  report.num_merged = n - dt.number_of_vertices();

  // Local spacing from the local density: k points within the k-th neighbour distance d_k cover
  // pi d_k^2, so one point has sqrt(pi / k) d_k of spacing (the step of a raster, the mean
  // spacing of irregular samples, whose nearest-neighbour distances scatter by a factor of
  // several). Taken from a k-d tree, not from Delaunay edges, so that the edges bridging a gap
  // do not inflate it; then the median over a vertex and its Delaunay ring, robust against a
  // one-sided (rim) neighbourhood. 3D lengths, so that steep flanks count fully.
  auto edge_length = [&](uint32_t a, uint32_t b) { return (pts[a] - pts[b]).norm(); };
  const int k_density = static_cast<int>(std::min<size_t>(10, n - 1));
  std::vector<double> density_spacing(n, 0.0), nn(n, 0.0);
  {
    const NeighborIndex index(pts);
    ParallelFor(n, [&](size_t begin, size_t end) {
      std::vector<double> d2;
      for (size_t i = begin; i < end; ++i) {
        index.Nearest(pts[i], k_density + 1, &d2);
        density_spacing[i] = std::sqrt(M_PI / k_density * d2.back());
        // Nearest neighbour beyond coincident points, for the report.
        for (double d : d2)
          if (d > 0) {
            nn[i] = std::sqrt(d);
            break;
          }
      }
    });
  }
  std::vector<double> spacing(n, 0.0), ring, all_nn;
  all_nn.reserve(dt.number_of_vertices());
  for (auto v = dt.finite_vertices_begin(); v != dt.finite_vertices_end(); ++v) {
    ring.clear();
    ring.push_back(density_spacing[v->info()]);
    auto c = dt.incident_vertices(v), done = c;
    do {
      if (!dt.is_infinite(c)) ring.push_back(density_spacing[c->info()]);
    } while (++c != done);
    spacing[v->info()] = Median(ring);
    all_nn.push_back(nn[v->info()]);
  }
  report.median_spacing_mm = Median(all_nn);

  // Index the finite faces; record which of their edges are too long.
  int64_t num_faces = 0;
  for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) f->info() = num_faces++;
  for (auto f = dt.all_faces_begin(); f != dt.all_faces_end(); ++f)
    if (dt.is_infinite(f)) f->info() = -1;
  report.delaunay_triangles = static_cast<size_t>(num_faces);
  std::vector<Delaunay::Face_handle> faces(static_cast<size_t>(num_faces));
  std::vector<uint8_t> long_edges(static_cast<size_t>(num_faces),
                                  0);  // bit i: edge opposite vertex i
  for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) {
    faces[static_cast<size_t>(f->info())] = f;
    uint8_t bits = 0;
    for (int i = 0; i < 3; ++i) {
      const uint32_t a = f->vertex(Delaunay::ccw(i))->info(),
                     b = f->vertex(Delaunay::cw(i))->info();
      if (edge_length(a, b) > options.max_edge_factor * 0.5 * (spacing[a] + spacing[b]))
        bits |= static_cast<uint8_t>(1u << i);
    }
    long_edges[static_cast<size_t>(f->info())] = bits;
  }

  // Peel from the convex hull inward: a face goes when its edge towards the outside (the hull or
  // an already removed face) is long. The notch and concave-outline slivers go in one sweep; the
  // surface behind a short boundary edge stays.
  // Also peeled: a boundary face whose angle opposite the exposed edge exceeds
  // max_boundary_angle_deg, a sliver of nearly collinear boundary points (a raster row on the
  // hull).
  const double cos_max_angle = std::cos(options.max_boundary_angle_deg * M_PI / 180.0);
  auto peelable = [&](int64_t id, int i) {
    if (long_edges[static_cast<size_t>(id)] >> i & 1u) return true;
    const auto f = faces[static_cast<size_t>(id)];
    const Vec3& apex = pts[f->vertex(i)->info()];
    const Vec3 a = pts[f->vertex(Delaunay::ccw(i))->info()] - apex;
    const Vec3 b = pts[f->vertex(Delaunay::cw(i))->info()] - apex;
    const double denom = a.norm() * b.norm();
    return denom == 0 || a.dot(b) / denom < cos_max_angle;
  };
  std::vector<uint8_t> removed(static_cast<size_t>(num_faces), 0);
  std::vector<int64_t> stack;
  for (int64_t id = 0; id < num_faces; ++id) {
    const auto f = faces[static_cast<size_t>(id)];
    for (int i = 0; i < 3; ++i)
      if (f->neighbor(i)->info() < 0 && !removed[static_cast<size_t>(id)] && peelable(id, i)) {
        removed[static_cast<size_t>(id)] = 1;
        stack.push_back(id);
      }
  }
  while (!stack.empty()) {
    const int64_t id = stack.back();
    stack.pop_back();
    ++report.removed_from_hull;
    const auto f = faces[static_cast<size_t>(id)];
    for (int i = 0; i < 3; ++i) {
      const int64_t g = f->neighbor(i)->info();
      if (g < 0 || removed[static_cast<size_t>(g)]) continue;
      // The edge g shares with f, seen from g.
      const int j = faces[static_cast<size_t>(g)]->index(f);
      if (!peelable(g, j)) continue;
      removed[static_cast<size_t>(g)] = 1;
      stack.push_back(g);
    }
  }
  if (options.remove_interior_gaps)
    for (int64_t id = 0; id < num_faces; ++id)
      if (!removed[static_cast<size_t>(id)] && long_edges[static_cast<size_t>(id)]) {
        removed[static_cast<size_t>(id)] = 1;
        ++report.removed_in_gaps;
      }

  Mesh mesh;
  mesh.vertices = pts;
  mesh.triangles.reserve(static_cast<size_t>(num_faces) - report.removed_from_hull -
                         report.removed_in_gaps);
  for (int64_t id = 0; id < num_faces; ++id) {
    if (removed[static_cast<size_t>(id)]) continue;
    const auto f = faces[static_cast<size_t>(id)];
    mesh.triangles.push_back({f->vertex(0)->info(), f->vertex(1)->info(), f->vertex(2)->info()});
  }
  report.seconds = timer.Seconds();
  LogDebug(what, ": triangulated ", n, " points into ", mesh.NumTriangles(), " triangles (",
           report.removed_from_hull, " peeled, ", report.removed_in_gaps, " in gaps) in ",
           report.seconds, " s");
  if (report_out) *report_out = report;
  return mesh;
}

}  // namespace lensqc::metrology
