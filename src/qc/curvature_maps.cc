#include "qc/curvature_maps.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/power.h"
#include "metrology/jet_curvature.h"
#include "metrology/probe.h"
#include "metrology/triangulate.h"
#include "reports/csv.h"
#include "reports/page.h"

namespace lensqc::qc {
namespace {

void AddPower(SurfacePowerMap& f, const SurfaceCurvature& c, double index, bool valid) {
  const SurfacePower p = PowerFromCurvature(c, index);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  f.mean_sphere_dpt.push_back(valid ? p.mean_sphere_dpt : nan);
  f.cylinder_dpt.push_back(valid ? p.cylinder_dpt : nan);
  f.axis_deg.push_back(valid ? p.axis_deg : nan);
  f.gaussian_per_m2.push_back(valid ? p.gaussian_per_m2 : nan);
  f.k1_per_m.push_back(valid ? c.k1 * 1e3 : nan);
  f.k2_per_m.push_back(valid ? c.k2 * 1e3 : nan);
}

SurfacePowerMap DesignPower(const CurvatureMapsOptions& o) {
  const nurbs::Design d = nurbs::ReadDesign(o.design_path, o.design);
  SurfacePowerMap f{"design", d.surface->Tessellate(o.design_chord_mm).mesh, {}, {}, {}, {}, {}, {}};
  const std::vector<FootPoint> feet = d.surface->ProjectAll(f.mesh.vertices);
  for (size_t i = 0; i < feet.size(); ++i) {
    const Vec3& v = f.mesh.vertices[i];
    const bool inside =
        o.design_aperture_mm <= 0 || v.head<2>().norm() <= 0.5 * o.design_aperture_mm;
    AddPower(f, d.surface->Curvature(feet[i].uv), o.refractive_index, inside);
  }
  LogInfo("design ", d.path.string(), " face ", d.face_index, ": ", f.mesh.NumTriangles(),
          " triangles at ", o.design_chord_mm, " mm chord");
  return f;
}

SurfacePowerMap MeasuredPower(const CurvatureMapsOptions& o) {
  metrology::PointSetReport read_report;
  PointSet points = metrology::ReadPointSet(o.measured_path, o.read, &read_report);
  metrology::RequireAreaCoverage(o.measured_path, points.points,
                                 read_report.duplicate_indices.size(),
                                 static_cast<size_t>(std::max(o.jet_k, 6)));
  metrology::TriangulationReport tri;
  Mesh mesh = metrology::Triangulate(points, {}, &tri);
  metrology::JetOptions jo;
  jo.k = o.jet_k;
  jo.fitting_degree = o.jet_degree;
  jo.towards = tri.plane_normal;  // before registration the probing side is +z of the best-fit plane
  jo.Validate();
  if (o.probe_radius_mm > 0) {
    points = metrology::CompensateProbeWithJetNormals(points, o.probe_radius_mm, jo);
    mesh.vertices = points.points;
  }
  const std::vector<SurfaceCurvature> curv = metrology::JetCurvature(points.points, jo);
  SurfacePowerMap f{"measured", std::move(mesh), {}, {}, {}, {}, {}, {}};
  for (const SurfaceCurvature& c : curv) AddPower(f, c, o.refractive_index, true);
  LogInfo("measurement ", points.source_path, ": ", points.size(), " points, ",
          f.mesh.NumTriangles(), " triangles, jet k = ", jo.k, ", degree ", jo.fitting_degree);
  return f;
}

void WriteValues(const SurfacePowerMap& f, const std::filesystem::path& path) {
  reports::CsvTable t;
  t.columns = {"x_mm", "y_mm", "z_mm", "mean_sphere_dpt", "cylinder_dpt", "axis_deg",
               "gaussian_per_m2", "k1_per_m", "k2_per_m"};
  for (size_t i = 0; i < f.mesh.NumVertices(); ++i) {
    const Vec3& v = f.mesh.vertices[i];
    t.rows.push_back({v.x(), v.y(), v.z(), f.mean_sphere_dpt[i], f.cylinder_dpt[i], f.axis_deg[i],
                      f.gaussian_per_m2[i], f.k1_per_m[i], f.k2_per_m[i]});
  }
  reports::WriteCsv(t, path);
}

struct MapKind {
  CurvatureMapSelection selection;
  std::string file, title, unit;
  std::vector<double> SurfacePowerMap::*values;
  bool from_zero;  // cylinder: the scale starts at 0
};

}  // namespace

void CurvatureMapsOptions::Validate() const {
  if (design_path.empty() && measured_path.empty())
    throw InvalidInputError("curvature maps need a design and/or a measured file");
  if (!(design_chord_mm > 0) || !std::isfinite(design_chord_mm))
    throw InvalidInputError(Str("design chord must be positive, got ", design_chord_mm, " mm"));
  if (!(design_aperture_mm >= 0) || !std::isfinite(design_aperture_mm))
    throw InvalidInputError(Str("aperture must be >= 0 mm, got ", design_aperture_mm));
  if (!(probe_radius_mm >= 0) || !std::isfinite(probe_radius_mm))
    throw InvalidInputError(Str("probe radius must not be negative, got ", probe_radius_mm));
  if (!(iso_step_dpt >= 0) || !std::isfinite(iso_step_dpt))
    throw InvalidInputError(Str("iso-line step must not be negative, got ", iso_step_dpt));
  ValidateRefractiveIndex(refractive_index);
  design.Validate();
}

FiniteSpan FiniteSpanOf(const std::vector<double>& values) {
  FiniteSpan s{INFINITY, -INFINITY};
  for (double x : values)
    if (std::isfinite(x)) s.min = std::min(s.min, x), s.max = std::max(s.max, x);
  return s;
}

CurvatureMapsResult ComputeCurvatureMaps(const CurvatureMapsOptions& options) {
  options.Validate();
  CurvatureMapsResult r;
  if (!options.design_path.empty()) r.fields.push_back(DesignPower(options));
  if (!options.measured_path.empty()) r.fields.push_back(MeasuredPower(options));
  return r;
}

std::vector<std::filesystem::path> WriteCurvatureMaps(const CurvatureMapsResult& result,
                                                      const CurvatureMapsOptions& options,
                                                      const std::filesystem::path& out_dir) {
  EnsureDirectory(out_dir);
  std::vector<std::filesystem::path> written;
  const std::vector<MapKind> kinds = {
      {CurvatureMapSelection::kMeanSphere, "mean_sphere", "mean sphere", "D",
       &SurfacePowerMap::mean_sphere_dpt, false},
      {CurvatureMapSelection::kCylinder, "cylinder", "cylinder", "D", &SurfacePowerMap::cylinder_dpt,
       true},
      {CurvatureMapSelection::kGaussian, "gauss", "Gaussian curvature", "1/m^2",
       &SurfacePowerMap::gaussian_per_m2, false}};
  const double iso = options.iso_step_dpt;
  for (const MapKind& kind : kinds) {
    if (options.maps != CurvatureMapSelection::kAll && options.maps != kind.selection) continue;
    std::vector<const std::vector<double>*> all;
    for (const SurfacePowerMap& f : result.fields) all.push_back(&(f.*kind.values));
    reports::ValueRange range =
        reports::CommonRange(all, 0.5, false, kind.unit == "D" ? 0.25 : 1.0);
    if (kind.from_zero) range.min = 0.0;
    reports::Page page;
    page.title = "lensqc curvature: " + kind.title;
    page.header_lines = {Str("refractive index ", options.refractive_index, "; ",
                             result.fields.size() > 1 ? "common colour scale; " : "",
                             kind.unit == "D" ? Str("iso-lines every ", iso, " D") : "")};
    page.columns = static_cast<int>(result.fields.size());
    for (const SurfacePowerMap& f : result.fields) {
      reports::MapPanel panel;
      panel.title = (f.label == "design" ? "design (design frame)" : "measured (machine frame)");
      panel.unit = kind.unit;
      panel.mesh = &f.mesh;
      panel.values = f.*kind.values;
      panel.range = range;
      panel.palette = reports::Palette::kViridis;
      panel.iso_step = kind.unit == "D" ? iso : 0.0;
      page.panels.push_back(std::move(panel));
    }
    written.push_back(out_dir / (kind.file + ".png"));
    reports::WritePagePng(page, written.back());
  }
  for (const SurfacePowerMap& f : result.fields) {
    written.push_back(out_dir / (f.label + "_power.csv"));
    WriteValues(f, written.back());
  }
  return written;
}

}  // namespace lensqc::qc
