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
#include "core/statistics.h"
#include "core/timer.h"
#include "core/neighbor_index.h"
#include "core/parallel.h"

namespace lensqc::metrology {
namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Vb = CGAL::Triangulation_vertex_base_with_info_2<uint32_t, K>;
using Fb = CGAL::Triangulation_face_base_with_info_2<int64_t, K>;
using Tds = CGAL::Triangulation_data_structure_2<Vb, Fb>;
using Delaunay = CGAL::Delaunay_triangulation_2<K, Tds>;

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

namespace {

// The least-squares plane of the points: (e1, e2, normal) right-handed, the normal towards +z.
struct BestFitPlane {
  Vec3 centroid, normal, e1, e2;
};

void RequireTriangulable(const std::vector<Vec3>& pts, const std::string& what) {
  const size_t n = pts.size();
  if (n < 3) throw InvalidInputError(Str(what, ": need at least 3 points to triangulate, got ", n));
  if (n > std::numeric_limits<uint32_t>::max())
    throw InvalidInputError(Str(what, ": too many points for 32-bit indices"));
  for (size_t i = 0; i < n; ++i)
    if (!pts[i].allFinite()) throw InvalidInputError(Str(what, ": point ", i, " is not finite"));
}

// Best-fit plane by PCA (two passes: centre first, for precision far from the origin).
BestFitPlane FitPlane(const std::vector<Vec3>& pts, const std::string& what) {
  const size_t n = pts.size();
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
  BestFitPlane plane;
  plane.centroid = centroid;
  plane.normal = eig.eigenvectors().col(0).normalized();
  if (plane.normal.z() < 0) plane.normal = -plane.normal;
  plane.e1 = eig.eigenvectors().col(2).normalized();
  plane.e2 = plane.normal.cross(plane.e1);  // CCW in 2D = CCW seen from +normal
  return plane;
}

// The 2D Delaunay triangulation of the points projected onto the plane; vertex info = index.
void DelaunayInPlane(const std::vector<Vec3>& pts, const BestFitPlane& plane,
                     const std::string& what, Delaunay& dt) {
  std::vector<std::pair<K::Point_2, uint32_t>> planar;
  planar.reserve(pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    const Vec3 d = pts[i] - plane.centroid;
    planar.emplace_back(K::Point_2(d.dot(plane.e1), d.dot(plane.e2)), static_cast<uint32_t>(i));
  }
  dt.insert(planar.begin(), planar.end());  // spatially sorted insertion
  if (dt.dimension() < 2)
    throw InvalidInputError(Str(what, ": all points lie on a line in the best-fit plane"));
}

// Local spacing from the local density: k points within the k-th neighbour distance d_k cover
// pi d_k^2, so one point has sqrt(pi / k) d_k of spacing (the step of a raster, the mean
// spacing of irregular samples, whose nearest-neighbour distances scatter by a factor of
// several). Taken from a k-d tree, not from Delaunay edges, so that the edges bridging a gap
// do not inflate it; then the median over a vertex and its Delaunay ring, robust against a
// one-sided (rim) neighbourhood. 3D lengths, so that steep flanks count fully. Returns the
// spacing per point; `median_nn_mm` receives the median nearest-neighbour distance.
std::vector<double> LocalSpacing(const std::vector<Vec3>& pts, const Delaunay& dt,
                                 double* median_nn_mm) {
  const size_t n = pts.size();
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
  *median_nn_mm = Median(std::move(all_nn));
  return spacing;
}

// The finite faces by index (face info = index, infinite faces -1) and, per face, which of its
// edges are too long: bit i for the edge opposite vertex i.
struct FaceTable {
  std::vector<Delaunay::Face_handle> faces;
  std::vector<uint8_t> long_edges;
};

FaceTable IndexFaces(Delaunay& dt, const std::vector<Vec3>& pts,
                     const std::vector<double>& spacing, double max_edge_factor) {
  int64_t num_faces = 0;
  for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) f->info() = num_faces++;
  for (auto f = dt.all_faces_begin(); f != dt.all_faces_end(); ++f)
    if (dt.is_infinite(f)) f->info() = -1;
  FaceTable table;
  table.faces.resize(static_cast<size_t>(num_faces));
  table.long_edges.assign(static_cast<size_t>(num_faces), 0);
  for (auto f = dt.finite_faces_begin(); f != dt.finite_faces_end(); ++f) {
    table.faces[static_cast<size_t>(f->info())] = f;
    uint8_t bits = 0;
    for (int i = 0; i < 3; ++i) {
      const uint32_t a = f->vertex(Delaunay::ccw(i))->info(),
                     b = f->vertex(Delaunay::cw(i))->info();
      if ((pts[a] - pts[b]).norm() > max_edge_factor * 0.5 * (spacing[a] + spacing[b]))
        bits |= static_cast<uint8_t>(1u << i);
    }
    table.long_edges[static_cast<size_t>(f->info())] = bits;
  }
  return table;
}

// Peel from the convex hull inward: a face goes when its edge towards the outside (the hull or
// an already removed face) is long. The notch and concave-outline slivers go in one sweep; the
// surface behind a short boundary edge stays.
// Also peeled: a boundary face whose angle opposite the exposed edge exceeds
// max_boundary_angle_deg, a sliver of nearly collinear boundary points (a raster row on the
// hull). Returns the removed flag per face; counts the peeled faces in `report`.
std::vector<uint8_t> PeelFromHull(const FaceTable& table, const std::vector<Vec3>& pts,
                                  const TriangulationOptions& options,
                                  TriangulationReport& report) {
  const int64_t num_faces = static_cast<int64_t>(table.faces.size());
  const double cos_max_angle = std::cos(options.max_boundary_angle_deg * M_PI / 180.0);
  auto peelable = [&](int64_t id, int i) {
    if (table.long_edges[static_cast<size_t>(id)] >> i & 1u) return true;
    const auto f = table.faces[static_cast<size_t>(id)];
    const Vec3& apex = pts[f->vertex(i)->info()];
    const Vec3 a = pts[f->vertex(Delaunay::ccw(i))->info()] - apex;
    const Vec3 b = pts[f->vertex(Delaunay::cw(i))->info()] - apex;
    const double denom = a.norm() * b.norm();
    return denom == 0 || a.dot(b) / denom < cos_max_angle;
  };
  std::vector<uint8_t> removed(static_cast<size_t>(num_faces), 0);
  std::vector<int64_t> stack;
  for (int64_t id = 0; id < num_faces; ++id) {
    const auto f = table.faces[static_cast<size_t>(id)];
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
    const auto f = table.faces[static_cast<size_t>(id)];
    for (int i = 0; i < 3; ++i) {
      const int64_t g = f->neighbor(i)->info();
      if (g < 0 || removed[static_cast<size_t>(g)]) continue;
      // The edge g shares with f, seen from g.
      const int j = table.faces[static_cast<size_t>(g)]->index(f);
      if (!peelable(g, j)) continue;
      removed[static_cast<size_t>(g)] = 1;
      stack.push_back(g);
    }
  }
  return removed;
}

// Faces with a long edge left inside the surface (holes in the measurement) are removed too.
void RemoveInteriorGaps(const FaceTable& table, std::vector<uint8_t>& removed,
                        TriangulationReport& report) {
  for (size_t id = 0; id < table.faces.size(); ++id)
    if (!removed[id] && table.long_edges[id]) {
      removed[id] = 1;
      ++report.removed_in_gaps;
    }
}

Mesh KeptFaces(const std::vector<Vec3>& pts, const FaceTable& table,
               const std::vector<uint8_t>& removed, const TriangulationReport& report) {
  Mesh mesh;
  mesh.vertices = pts;
  mesh.triangles.reserve(table.faces.size() - report.removed_from_hull - report.removed_in_gaps);
  for (size_t id = 0; id < table.faces.size(); ++id) {
    if (removed[id]) continue;
    const auto f = table.faces[id];
    mesh.triangles.push_back({f->vertex(0)->info(), f->vertex(1)->info(), f->vertex(2)->info()});
  }
  return mesh;
}

}  // namespace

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
  RequireTriangulable(pts, what);
  const BestFitPlane plane = FitPlane(pts, what);
  report.plane_origin = plane.centroid;
  report.plane_normal = plane.normal;
  Delaunay dt;
  DelaunayInPlane(pts, plane, what, dt);
  report.num_merged = n - dt.number_of_vertices();
  const std::vector<double> spacing = LocalSpacing(pts, dt, &report.median_spacing_mm);
  const FaceTable table = IndexFaces(dt, pts, spacing, options.max_edge_factor);
  report.delaunay_triangles = table.faces.size();
  std::vector<uint8_t> removed = PeelFromHull(table, pts, options, report);
  if (options.remove_interior_gaps) RemoveInteriorGaps(table, removed, report);
  Mesh mesh = KeptFaces(pts, table, removed, report);
  report.seconds = timer.Seconds();
  LogDebug(what, ": triangulated ", n, " points into ", mesh.NumTriangles(), " triangles (",
           report.removed_from_hull, " peeled, ", report.removed_in_gaps, " in gaps) in ",
           report.seconds, " s");
  if (report_out) *report_out = report;
  return mesh;
}

}  // namespace lensqc::metrology
