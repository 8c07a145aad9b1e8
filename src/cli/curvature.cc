// lensqc curvature: colour-coded curvature and surface-power maps of a design (analytic curvature
// of the exact surface) and/or a measurement (jet fitting over the triangulated points).
#include <algorithm>
#include <cmath>
#include <iomanip>
#include <iostream>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/atomic_file.h"
#include "core/log.h"
#include "core/power.h"
#include "metrology/jet_curvature.h"
#include "metrology/point_set_io.h"
#include "metrology/probe.h"
#include "metrology/triangulate.h"
#include "nurbs/design.h"
#include "reports/csv.h"
#include "reports/page.h"

namespace lensqc::cli {
namespace {

// One surface's power per mesh vertex.
struct PowerField {
  std::string label;  // "design" or "measured"
  Mesh mesh;          // map geometry (design frame or measurement frame)
  std::vector<double> mean_sphere_dpt, cylinder_dpt, axis_deg, gaussian_per_m2, k1_per_m, k2_per_m;

  void Add(const SurfaceCurvature& c, double index, bool valid) {
    const SurfacePower p = PowerFromCurvature(c, index);
    const double nan = std::numeric_limits<double>::quiet_NaN();
    mean_sphere_dpt.push_back(valid ? p.mean_sphere_dpt : nan);
    cylinder_dpt.push_back(valid ? p.cylinder_dpt : nan);
    axis_deg.push_back(valid ? p.axis_deg : nan);
    gaussian_per_m2.push_back(valid ? p.gaussian_per_m2 : nan);
    k1_per_m.push_back(valid ? c.k1 * 1e3 : nan);
    k2_per_m.push_back(valid ? c.k2 * 1e3 : nan);
  }
};

PowerField DesignPower(const Args& args, double index, double aperture_mm) {
  const nurbs::Design d = nurbs::ReadDesign(args.Get("design"), DesignOptionsFrom(args));
  const double chord = args.GetDouble("chord-mm");
  if (!(chord > 0)) throw UsageError("option --chord-mm must be positive");
  PowerField f{"design", d.surface->Tessellate(chord).mesh, {}, {}, {}, {}, {}, {}};
  const std::vector<FootPoint> feet = d.surface->ProjectAll(f.mesh.vertices);
  for (size_t i = 0; i < feet.size(); ++i) {
    const Vec3& v = f.mesh.vertices[i];
    const bool inside = aperture_mm <= 0 || v.head<2>().norm() <= 0.5 * aperture_mm;
    f.Add(d.surface->Curvature(feet[i].uv), index, inside);
  }
  LogInfo("design ", d.path.string(), " face ", d.face_index, ": ", f.mesh.NumTriangles(),
          " triangles at ", chord, " mm chord");
  return f;
}

PowerField MeasuredPower(const Args& args, double index) {
  metrology::PointSetReadOptions ro;
  ro.unit = metrology::ParseLengthUnit(args.Get("units"));
  metrology::PointSetReport read_report;
  PointSet points = metrology::ReadPointSet(args.Get("measured"), ro, &read_report);
  metrology::RequireAreaCoverage(args.Get("measured"), points.points,
                                 read_report.duplicate_indices.size(),
                                 static_cast<size_t>(std::max(args.GetInt("k"), 6)));
  const double probe = args.GetDouble("probe-radius");
  if (probe < 0) throw UsageError("option --probe-radius must not be negative");
  metrology::TriangulationReport tri;
  Mesh mesh = metrology::Triangulate(points, {}, &tri);
  metrology::JetOptions jo;
  jo.k = args.GetInt("k");
  jo.fitting_degree = args.GetInt("degree");
  jo.towards = tri.plane_normal;  // before registration the probing side is +z of the best-fit plane
  jo.Validate();
  if (probe > 0) {
    // The ball centres lie on the offset surface, which shares the surface's normals; jet normals
    // are accurate up to the rim, where PCA normals of a one-sided neighbourhood are not.
    std::vector<Vec3> normals;
    metrology::JetCurvature(points.points, jo, &normals);
    points = metrology::CompensateProbe(points, probe, normals);
    mesh.vertices = points.points;
  }
  const std::vector<SurfaceCurvature> curv = metrology::JetCurvature(points.points, jo);
  PowerField f{"measured", std::move(mesh), {}, {}, {}, {}, {}, {}};
  for (const SurfaceCurvature& c : curv) f.Add(c, index, true);
  LogInfo("measurement ", points.source_path, ": ", points.size(), " points, ",
          f.mesh.NumTriangles(), " triangles, jet k = ", jo.k, ", degree ", jo.fitting_degree);
  return f;
}

void WriteValues(const PowerField& f, const std::filesystem::path& path) {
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
  std::string name, title, unit;
  std::vector<double> PowerField::*values;
  bool from_zero;  // cylinder: the scale starts at 0
};

}  // namespace

int RunCurvature(const std::vector<std::string>& argv) {
  Args args("curvature",
            "Curvature visualisation: maps of mean sphere, cylinder and Gaussian curvature of a\n"
            "design (analytic) and/or a measurement (jet fitting), on a common colour scale when\n"
            "both are given, with iso-lines, as PNG; the values per vertex or point as CSV.\n"
            "Surface power uses S = (n-1) H, C = (n-1) |k1-k2|, curvatures in 1/m.");
  args.Option("design", "FILE", "STEP or IGES design")
      .Option("face", "K", "force face K (0-based) instead of the selection rule")
      .Option("measured", "FILE", "measured points (.xyz, .csv, .ply)")
      .Option("units", "U", "unit of the measured coordinates: um, mm or m", "mm")
      .Option("probe-radius", "MM", "probe ball radius to compensate (0: surface points)", "0")
      .Option("index", "N", "refractive index (1.5, 1.53, 1.586, 1.6, 1.67, 1.74 or any)", "1.5")
      .Option("map", "M", "mean, cylinder, gauss or all", "all")
      .Option("iso-step", "D", "iso-line step of the power maps in dioptres (0: none)", "0.25")
      .Option("aperture-mm", "D", "limit the design map to this diameter (0: whole face)", "0")
      .Option("chord-mm", "C", "design tessellation chord tolerance", "0.005")
      .Option("k", "K", "jet fitting: neighbours per fit", "25")
      .Option("degree", "D", "jet fitting: polynomial degree", "2")
      .Option("out", "DIR", "output folder (created)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("design") && !args.Has("measured"))
    throw UsageError("curvature needs --design FILE and/or --measured FILE");
  if (!args.Has("out")) throw UsageError("curvature needs --out DIR");
  const double index = args.GetDouble("index");
  ValidateRefractiveIndex(index);
  const double iso = args.GetDouble("iso-step");
  if (iso < 0) throw UsageError("option --iso-step must not be negative");
  const std::string which = args.Get("map");
  if (which != "mean" && which != "cylinder" && which != "gauss" && which != "all")
    throw UsageError("option --map: expected mean, cylinder, gauss or all");

  std::vector<PowerField> fields;
  if (args.Has("design")) fields.push_back(DesignPower(args, index, args.GetDouble("aperture-mm")));
  if (args.Has("measured")) fields.push_back(MeasuredPower(args, index));

  const std::filesystem::path out = args.Get("out");
  EnsureDirectory(out);
  const std::vector<MapKind> kinds = {
      {"mean", "mean sphere", "D", &PowerField::mean_sphere_dpt, false},
      {"cylinder", "cylinder", "D", &PowerField::cylinder_dpt, true},
      {"gauss", "Gaussian curvature", "1/m^2", &PowerField::gaussian_per_m2, false}};
  for (const MapKind& kind : kinds) {
    if (which != "all" && which != kind.name) continue;
    std::vector<const std::vector<double>*> all;
    for (const PowerField& f : fields) all.push_back(&(f.*kind.values));
    reports::ValueRange range =
        reports::CommonRange(all, 0.5, false, kind.unit == "D" ? 0.25 : 1.0);
    if (kind.from_zero) range.min = 0.0;
    reports::Page page;
    page.title = "lensqc curvature: " + kind.title;
    page.header_lines = {Str("refractive index ", index, "; ", fields.size() > 1 ? "common colour scale; " : "",
                             kind.unit == "D" ? Str("iso-lines every ", iso, " D") : "")};
    page.columns = static_cast<int>(fields.size());
    for (const PowerField& f : fields) {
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
    const std::string name = kind.name == "mean" ? "mean_sphere" : kind.name;
    reports::WritePagePng(page, out / (name + ".png"));
  }
  std::cout << std::fixed << std::setprecision(3);
  for (const PowerField& f : fields) {
    WriteValues(f, out / (f.label + "_power.csv"));
    auto finite_range = [](const std::vector<double>& v) {
      double lo = INFINITY, hi = -INFINITY;
      for (double x : v)
        if (std::isfinite(x)) lo = std::min(lo, x), hi = std::max(hi, x);
      return std::pair(lo, hi);
    };
    const auto [s_lo, s_hi] = finite_range(f.mean_sphere_dpt);
    const auto [c_lo, c_hi] = finite_range(f.cylinder_dpt);
    std::cout << f.label << ": mean sphere " << s_lo << " .. " << s_hi << " D, cylinder " << c_lo
              << " .. " << c_hi << " D (" << f.mesh.NumVertices() << " values)\n";
  }
  std::cout << "maps and values written to " << out.string() << "\n";
  return kExitOk;
}

}  // namespace lensqc::cli
