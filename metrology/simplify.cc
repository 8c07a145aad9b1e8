#include "metrology/simplify.h"

#include <CGAL/Polygon_mesh_processing/orient_polygon_soup.h>
#include <CGAL/Polygon_mesh_processing/polygon_soup_to_polygon_mesh.h>
#include <CGAL/Polygon_mesh_processing/repair_polygon_soup.h>
#include <CGAL/Simple_cartesian.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Count_stop_predicate.h>
#include <CGAL/Surface_mesh_simplification/edge_collapse.h>

#include <algorithm>
#include <array>
#include <functional>

#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"

namespace lensqc::metrology {
namespace {

using Kernel = CGAL::Simple_cartesian<double>;
using Point = Kernel::Point_3;
using SurfaceMesh = CGAL::Surface_mesh<Point>;
namespace PMP = CGAL::Polygon_mesh_processing;
namespace SMS = CGAL::Surface_mesh_simplification;

Vec3 MeanNormal(const std::vector<Vec3>& v, const std::vector<std::array<uint32_t, 3>>& t) {
  Vec3 n = Vec3::Zero();
  for (const auto& f : t) n += (v[f[1]] - v[f[0]]).cross(v[f[2]] - v[f[0]]);
  return n;
}

// Vertices referenced by triangles only, renumbered in order of first use.
Mesh Compact(const Mesh& mesh) {
  Mesh out;
  std::vector<int64_t> map(mesh.vertices.size(), -1);
  for (const auto& t : mesh.triangles) {
    std::array<uint32_t, 3> f{};
    for (int k = 0; k < 3; ++k) {
      if (map[t[k]] < 0) {
        map[t[k]] = int64_t(out.vertices.size());
        out.vertices.push_back(mesh.vertices[t[k]]);
      }
      f[k] = uint32_t(map[t[k]]);
    }
    out.triangles.push_back(f);
  }
  return out;
}

}  // namespace

void SimplifyOptions::Validate() const {
  if (target_triangles < 4)
    throw InvalidInputError(
        Str("SimplifyOptions.target_triangles = ", target_triangles, " (must be >= 4)"));
}

Mesh Simplify(const Mesh& mesh, const SimplifyOptions& options, SimplifyReport* report) {
  options.Validate();
  mesh.Validate("Simplify input");
  if (mesh.triangles.empty()) throw InvalidInputError("Simplify: the mesh has no triangles");
  const Timer timer;
  SimplifyReport rep;
  rep.input_triangles = mesh.NumTriangles();
  if (mesh.NumTriangles() <= options.target_triangles) {
    Mesh out = Compact(mesh);
    rep.output_triangles = out.NumTriangles();
    rep.seconds = timer.Seconds();
    if (report) *report = rep;
    return out;
  }

  std::vector<Point> points;
  points.reserve(mesh.vertices.size());
  for (const Vec3& v : mesh.vertices) points.emplace_back(v.x(), v.y(), v.z());
  std::vector<std::array<std::size_t, 3>> polygons;
  polygons.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles) polygons.push_back({t[0], t[1], t[2]});
  PMP::repair_polygon_soup(points, polygons);
  const size_t before = points.size();
  PMP::orient_polygon_soup(points, polygons);
  rep.repaired_vertices = points.size() - before;
  SurfaceMesh sm;
  PMP::polygon_soup_to_polygon_mesh(points, polygons, sm);

  // The stop predicate counts edges; the input's edge/face ratio converts the triangle target.
  const double edges_per_face =
      double(sm.number_of_edges()) / double(std::max<size_t>(1, sm.number_of_faces()));
  SMS::Count_stop_predicate<SurfaceMesh> stop(
      static_cast<std::size_t>(edges_per_face * double(options.target_triangles)));
  rep.collapsed_edges = size_t(SMS::edge_collapse(sm, stop));
  sm.collect_garbage();

  Mesh out;
  out.vertices.reserve(sm.number_of_vertices());
  for (const SurfaceMesh::Vertex_index v : sm.vertices()) {
    const Point& p = sm.point(v);
    out.vertices.emplace_back(p.x(), p.y(), p.z());
  }
  for (const SurfaceMesh::Face_index f : sm.faces()) {
    std::array<uint32_t, 3> tri{};
    int k = 0;
    for (const SurfaceMesh::Vertex_index v : CGAL::vertices_around_face(sm.halfedge(f), sm)) {
      if (k < 3) tri[k] = uint32_t(v.idx());
      ++k;
    }
    if (k == 3) out.triangles.push_back(tri);
  }
  // orient_polygon_soup orients each connected part on its own; keep the input's side.
  if (MeanNormal(out.vertices, out.triangles).dot(MeanNormal(mesh.vertices, mesh.triangles)) < 0)
    for (auto& t : out.triangles) std::swap(t[1], t[2]);
  rep.output_triangles = out.NumTriangles();
  rep.seconds = timer.Seconds();
  LogDebug("simplify: ", rep.input_triangles, " -> ", rep.output_triangles, " triangles in ",
           rep.seconds, " s");
  if (report) *report = rep;
  return out;
}

std::vector<Mesh> SimplifyLevels(const Mesh& mesh, std::vector<size_t> target_triangles) {
  // Finest first, each level decimated from the previous one: a coarse level costs a collapse
  // per removed edge of the finer level only, not of the whole input.
  std::sort(target_triangles.begin(), target_triangles.end(), std::greater<>());
  std::vector<Mesh> levels;
  for (size_t target : target_triangles) {
    SimplifyOptions o;
    o.target_triangles = target;
    levels.push_back(Simplify(levels.empty() ? mesh : levels.back(), o));
  }
  std::reverse(levels.begin(), levels.end());
  return levels;
}

}  // namespace lensqc::metrology
