#include "nurbs/sag_grid_design.h"

#include <BRepBuilderAPI_MakeFace.hxx>
#include <BRepGProp.hxx>
#include <GProp_GProps.hxx>
#include <Geom_BSplineSurface.hxx>
#include <Precision.hxx>
#include <Standard_Failure.hxx>
#include <TopoDS_Face.hxx>
#include <cmath>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "nurbs/complete_spline.h"
#include "nurbs/face_surface.h"

namespace lensqc::nurbs {
namespace {

constexpr int kMaxNodes = 2001;

// The largest rectangle of known nodes (maximal rectangle under the histogram of known runs per
// column, one row at a time); ties go to the rectangle whose centre is nearest the grid centre.
SagGridCoverage LargestKnownRectangle(const SagGrid& g) {
  SagGridCoverage best;
  long best_area = 0;
  double best_offset = 0;
  std::vector<int> height(static_cast<size_t>(g.columns), 0);
  const double cc = 0.5 * (g.columns - 1), cr = 0.5 * (g.rows - 1);
  for (int r = 0; r < g.rows; ++r) {
    for (int c = 0; c < g.columns; ++c)
      height[static_cast<size_t>(c)] =
          std::isfinite(g.At(c, r)) ? height[static_cast<size_t>(c)] + 1 : 0;
    // Every maximal rectangle with its bottom on row r: for each column, the widest run of
    // columns at least as high, from two monotonic stacks (linear in the columns).
    std::vector<int> lefts(static_cast<size_t>(g.columns)), rights(static_cast<size_t>(g.columns));
    std::vector<int> stack;
    for (int c = 0; c < g.columns; ++c) {
      while (!stack.empty() &&
             height[static_cast<size_t>(stack.back())] >= height[static_cast<size_t>(c)])
        stack.pop_back();
      lefts[static_cast<size_t>(c)] = stack.empty() ? 0 : stack.back() + 1;
      stack.push_back(c);
    }
    stack.clear();
    for (int c = g.columns - 1; c >= 0; --c) {
      while (!stack.empty() &&
             height[static_cast<size_t>(stack.back())] >= height[static_cast<size_t>(c)])
        stack.pop_back();
      rights[static_cast<size_t>(c)] = stack.empty() ? g.columns - 1 : stack.back() - 1;
      stack.push_back(c);
    }
    for (int c = 0; c < g.columns; ++c) {
      const int h = height[static_cast<size_t>(c)];
      if (h == 0) continue;
      const int left = lefts[static_cast<size_t>(c)], right = rights[static_cast<size_t>(c)];
      const long area = static_cast<long>(h) * (right - left + 1);
      const double offset = std::hypot(0.5 * (left + right) - cc, (r - 0.5 * (h - 1)) - cr);
      if (area > best_area || (area == best_area && offset < best_offset - 1e-12)) {
        best_area = area;
        best_offset = offset;
        best.first_column = left;
        best.last_column = right;
        best.first_row = r - h + 1;
        best.last_row = r;
      }
    }
  }
  best.nodes_used = static_cast<size_t>(best_area);
  best.nodes_known = g.KnownCount();
  return best;
}

TopoDS_Face InterpolatedFace(const SagGrid& g, const SagGridCoverage& cov) {
  const int nx = cov.last_column - cov.first_column + 1;
  const int ny = cov.last_row - cov.first_row + 1;
  const double hx = g.width_mm / (g.columns - 1), hy = g.height_mm / (g.rows - 1);
  // Parameters increase with x and y: i along x from first_column, j along y from last_row up.
  const internal::CompleteSpline sx(g.X(cov.first_column), hx, nx), sy(g.Y(cov.last_row), hy, ny);
  // The grid has values only: its end slopes and corner twists are one-sided differences.
  internal::BicubicNodeData data;
  data.z.resize(nx, ny);
  for (int i = 0; i < nx; ++i)
    for (int j = 0; j < ny; ++j) data.z(i, j) = g.At(cov.first_column + i, cov.last_row - j);
  data.zx.resize(2, ny);
  for (int j = 0; j < ny; ++j) {
    const Eigen::VectorXd row = data.z.col(j);
    data.zx(0, j) = sx.StartSlope(row);
    data.zx(1, j) = sx.EndSlope(row);
  }
  data.zy.resize(nx, 2);
  for (int i = 0; i < nx; ++i) {
    const Eigen::VectorXd column = data.z.row(i).transpose();
    data.zy(i, 0) = sy.StartSlope(column);
    data.zy(i, 1) = sy.EndSlope(column);
  }
  for (int end = 0; end < 2; ++end) {
    const Eigen::VectorXd slopes = data.zy.col(end);
    data.zxy(0, end) = sx.StartSlope(slopes);
    data.zxy(1, end) = sx.EndSlope(slopes);
  }
  Handle(Geom_BSplineSurface) s = internal::CompleteBicubicSurface(sx, sy, data);
  BRepBuilderAPI_MakeFace make(s, Precision::Confusion());
  if (!make.IsDone()) throw SolverError("sag grid: OpenCASCADE could not make a face");
  return make.Face();
}

}  // namespace

std::shared_ptr<const ExactSurface> MakeSagGridSurface(const SagGrid& grid,
                                                       const std::string& description,
                                                       SagGridCoverage* coverage) {
  grid.Validate(description);
  const SagGridCoverage cov = LargestKnownRectangle(grid);
  if (cov.last_column - cov.first_column < 3 || cov.last_row - cov.first_row < 3)
    throw InvalidInputError(Str(description, ": no 4 x 4 block of known nodes to interpolate (",
                                cov.nodes_known, " of ", grid.z_mm.size(), " nodes known)"));
  // The spline's collocation systems are solved densely: beyond 2001 nodes a side the memory
  // (32 MB at 2001) and time grow as the square and cube; 2001 is 100 mm at 0.05 mm.
  if (cov.last_column - cov.first_column >= kMaxNodes || cov.last_row - cov.first_row >= kMaxNodes)
    throw InvalidInputError(Str(description, ": the known nodes span ",
                                cov.last_column - cov.first_column + 1, " x ",
                                cov.last_row - cov.first_row + 1,
                                "; a sag grid design has at most ", kMaxNodes, " nodes a side"));
  if (coverage) *coverage = cov;
  try {
    return internal::MakeFaceSurface(
        InterpolatedFace(grid, cov),
        Str("bicubic interpolation of columns ", cov.first_column, "-", cov.last_column, ", rows ",
            cov.first_row, "-", cov.last_row, " of ", description));
  } catch (const Standard_Failure& e) {
    throw SolverError(
        Str(description, ": OpenCASCADE failed on the sag grid surface: ", e.GetMessageString()));
  }
}

Design ReadSagGridDesign(const std::filesystem::path& path) {
  const std::string where = path.string();
  const SagGrid grid = ReadSagGrid(path);
  SagGridCoverage cov;
  Design design;
  design.path = path;
  design.format = "SDF";
  design.declared_unit = "mm";
  design.surface = MakeSagGridSurface(grid, where, &cov);
  FaceInfo info;
  info.index = 0;
  info.surface_type = "BSplineSurface";
  const TopoDS_Face* face = internal::FaceOf(*design.surface);
  GProp_GProps props;
  BRepGProp::SurfaceProperties(*face, props);
  info.area_mm2 = props.Mass();
  const gp_Pnt c = props.CentreOfMass();
  info.centroid = Vec3(c.X(), c.Y(), c.Z());
  info.bounds = design.surface->Bounds();
  info.projected_area_xy_mm2 = internal::ProjectedAreaXy(*design.surface);
  design.faces.push_back(info);
  design.face_index = 0;
  design.selection_rule = Str(
      "sag grid ", grid.eye, " ", grid.surface, " ", grid.columns, " x ", grid.rows, " nodes over ",
      grid.width_mm, " x ", grid.height_mm, " mm; bicubic interpolation of columns ",
      cov.first_column, "-", cov.last_column, ", rows ", cov.first_row, "-", cov.last_row, " (",
      cov.nodes_used, " of ", cov.nodes_known, " known nodes",
      cov.nodes_used < cov.nodes_known ? ": the largest fully known rectangle" : "", ")");
  if (cov.nodes_used < cov.nodes_known)
    LogWarning(where, ": ", cov.nodes_known - cov.nodes_used,
               " known nodes lie outside the largest fully known rectangle and are not used");
  LogInfo("read ", where, " (SDF): ", design.selection_rule);
  return design;
}

}  // namespace lensqc::nurbs
