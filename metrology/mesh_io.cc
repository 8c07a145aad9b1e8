// The one translation unit with CGAL's file I/O.
#include "metrology/mesh_io.h"

#include <CGAL/IO/OBJ.h>
#include <CGAL/IO/OFF.h>
#include <CGAL/IO/PLY.h>
#include <CGAL/IO/STL.h>
#include <CGAL/Simple_cartesian.h>

#include <cctype>
#include <cmath>
#include <system_error>
#include <vector>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/log.h"
#include "core/text.h"
#include "core/atomic_file.h"

namespace lensqc::metrology {
namespace {

namespace fs = std::filesystem;
using Kernel = CGAL::Simple_cartesian<double>;
using Point = Kernel::Point_3;
using Polygon = std::vector<std::size_t>;

enum class MeshFormat { kPly, kObj, kStl, kOff };

MeshFormat FormatOf(const fs::path& path) {
  const std::string ext = AsciiLower(path.extension().string());
  if (ext == ".ply") return MeshFormat::kPly;
  if (ext == ".obj") return MeshFormat::kObj;
  if (ext == ".stl") return MeshFormat::kStl;
  if (ext == ".off") return MeshFormat::kOff;
  throw InvalidInputError(
      Str(path.string(), ": unknown mesh extension '", ext, "' (use .ply, .obj, .stl or .off)"));
}

}  // namespace

Mesh ReadMesh(const fs::path& path) {
  const std::string name = path.string();
  const MeshFormat format = FormatOf(path);
  OpenForReading(path);  // missing, a folder or unreadable
  std::error_code ec;
  if (fs::file_size(path, ec) == 0) throw InvalidInputError(AtLine(name, 0, "empty file"));
  std::vector<Point> points;
  std::vector<Polygon> polygons;
  bool ok = false;
  // CGAL throws on some malformed input and returns false on other: both become one error.
  // Quiet: CGAL would print its own diagnostics to std::cerr, outside lensqc's log.
  const auto quiet = CGAL::parameters::verbose(false);
  try {
    switch (format) {
      case MeshFormat::kPly:
        ok = CGAL::IO::read_PLY(name, points, polygons, quiet);
        break;
      case MeshFormat::kObj:
        ok = CGAL::IO::read_OBJ(name, points, polygons, quiet);
        break;
      case MeshFormat::kStl:
        ok = CGAL::IO::read_STL(name, points, polygons, quiet);
        break;
      case MeshFormat::kOff:
        ok = CGAL::IO::read_OFF(name, points, polygons, quiet);
        break;
    }
  } catch (const std::exception& e) {
    throw InvalidInputError(AtLine(name, 0, Str("cannot parse mesh: ", e.what())));
  }
  if (!ok) throw InvalidInputError(AtLine(name, 0, "cannot parse mesh (malformed or truncated)"));
  Mesh mesh;
  mesh.vertices.reserve(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    const Vec3 v(points[i].x(), points[i].y(), points[i].z());
    if (!v.allFinite())
      throw InvalidInputError(AtLine(name, 0, Str("vertex ", i, " is not finite")));
    mesh.vertices.push_back(v);
  }
  mesh.triangles.reserve(polygons.size());
  for (size_t f = 0; f < polygons.size(); ++f) {
    const Polygon& poly = polygons[f];
    if (poly.size() < 3)
      throw InvalidInputError(
          AtLine(name, 0, Str("face ", f, " has only ", poly.size(), " vertices")));
    for (size_t idx : poly)
      if (idx >= points.size())
        throw InvalidInputError(
            AtLine(name, 0, Str("face ", f, " refers to vertex ", idx, " of ", points.size())));
    // Fan from the first vertex: exact for the convex quads and polygons tessellators write.
    for (size_t i = 1; i + 1 < poly.size(); ++i)
      mesh.triangles.push_back({static_cast<uint32_t>(poly[0]), static_cast<uint32_t>(poly[i]),
                                static_cast<uint32_t>(poly[i + 1])});
  }
  LogDebug(name, ": read mesh with ", mesh.NumVertices(), " vertices, ", mesh.NumTriangles(),
           " triangles");
  return mesh;
}

void WriteMesh(const Mesh& mesh, const fs::path& path, const MeshWriteOptions& options) {
  options.Validate();
  const MeshFormat format = FormatOf(path);
  mesh.Validate(path.string());
  std::vector<Point> points;
  points.reserve(mesh.vertices.size());
  for (const Vec3& v : mesh.vertices) points.emplace_back(v.x(), v.y(), v.z());
  std::vector<std::array<std::size_t, 3>> triangles;
  triangles.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles) triangles.push_back({t[0], t[1], t[2]});
  WriteFileAtomically(path, [&](std::ostream& out) {
    const bool binary =
        options.binary && (format == MeshFormat::kPly || format == MeshFormat::kStl);
    CGAL::IO::set_mode(out, binary ? CGAL::IO::BINARY : CGAL::IO::ASCII);
    const auto np = CGAL::parameters::stream_precision(17);
    bool ok = false;
    switch (format) {
      case MeshFormat::kPly:
        ok = CGAL::IO::write_PLY(out, points, triangles, np);
        break;
      case MeshFormat::kObj:
        ok = CGAL::IO::write_OBJ(out, points, triangles, np);
        break;
      case MeshFormat::kStl:
        ok = CGAL::IO::write_STL(out, points, triangles, np);
        break;
      case MeshFormat::kOff:
        ok = CGAL::IO::write_OFF(out, points, triangles, np);
        break;
    }
    if (!ok) throw IoError(Str(path.string(), ": writing the mesh failed"));
  });
}

}  // namespace lensqc::metrology
