#include "qc/check/curvature_maps.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/power.h"
#include "metrology/jet_curvature.h"
#include "metrology/probe.h"
#include "metrology/triangulate.h"
#include "qc/check/check.h"
#include "reports/csv.h"
#include "reports/page.h"

namespace lensqc::qc {

std::string TwistText(const CurvatureRegistration& g) {
  if (g.undetermined.empty())
    return Str("lens rotated ", std::round(g.rotation_about_axis_deg * 1000) / 1000,
               "\u00b0 about the design axis on the machine");
  return Str(g.undetermined.size(), " direction", g.undetermined.size() > 1 ? "s" : "",
             " of the pose held, undetermined by the design's symmetry");
}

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

// The measurement registered to the design the way `lensqc check` does it: RunCheck with the
// maps' reading options (its registration stages and final fit, outliers left out of the fit).
// Throws InvalidInputError with the check's reason when the measurement cannot be registered.
CurvatureRegistration RegisterToDesign(const CurvatureMapsOptions& o) {
  CheckOptions c;
  c.design_path = o.design_path;
  c.measured_path = o.measured_path;
  c.face = o.design.face;
  c.units = o.read.unit;
  c.probe_radius_mm = o.probe_radius_given ? o.probe_radius_mm : kUnset;
  c.refractive_index = o.refractive_index_given ? o.refractive_index : kUnset;
  c.jet_k = o.jet_k;
  c.tessellation_cache_dir = o.tessellation_cache_dir;
  const CheckResult r = RunCheck(c);
  if (r.verdict == Verdict::kError)
    throw InvalidInputError(Str("the measurement ", o.measured_path.string(),
                                " cannot be registered to the design: ", r.reason,
                                " (without registration its map stays in the machine frame)"));
  if (!r.registration.converged)
    LogWarning("registration to the design: ", r.registration.termination);
  if (!r.plausibility.plausible)
    LogWarning("registration to the design looks implausible: ", r.plausibility.reason);
  CurvatureRegistration g;
  g.design_from_measurement = r.registration.design_from_measurement;
  g.residual_rms_um = r.registration.residual_rms_um;
  g.rotation_about_axis_deg = r.placement.rotation_about_axis_deg;
  g.points_used = r.points_used;
  for (const auto& u : r.registration.undetermined) g.undetermined.push_back(u.description);
  g.is_outlier = r.field.is_outlier;
  g.outliers = r.outliers;
  LogInfo("measurement registered to the design as 'lensqc check' does: residual RMS ",
          g.residual_rms_um, " um over ", g.points_used, " points, ", TwistText(g));
  return g;
}

// `design_from_machine` set: the points are moved into the design frame first, so that the map
// (and the cylinder axis) is in that frame; curvature itself does not depend on the frame.
// `outliers` (the check's flags, one per point read; empty: none) are left out of the map.
SurfacePowerMap MeasuredPower(const CurvatureMapsOptions& o,
                              const std::optional<Rigid3d>& design_from_machine,
                              const std::vector<uint8_t>& outliers) {
  metrology::PointSetReport read_report;
  PointSet points = metrology::ReadPointSet(o.measured_path, o.read, &read_report);
  if (outliers.size() == points.size()) {
    PointSet kept;
    kept.source_path = points.source_path;
    for (size_t i = 0; i < points.size(); ++i) {
      if (outliers[i]) continue;
      kept.points.push_back(points.points[i]);
      if (!points.source_lines.empty()) kept.source_lines.push_back(points.source_lines[i]);
      if (!points.normals.empty()) kept.normals.push_back(points.normals[i]);
    }
    if (kept.size() != points.size())
      LogInfo("measured map: ", points.size() - kept.size(),
              " gross outliers the check found are left out");
    points = std::move(kept);
  }
  metrology::RequireAreaCoverage(o.measured_path, points.points,
                                 read_report.duplicate_indices.size(),
                                 static_cast<size_t>(std::max(o.jet_k, 6)));
  if (design_from_machine)
    for (Vec3& p : points.points) p = *design_from_machine * p;
  metrology::TriangulationReport tri;
  Mesh mesh = metrology::Triangulate(points, {}, &tri);
  metrology::JetOptions jo;
  jo.k = o.jet_k;
  jo.fitting_degree = o.jet_degree;
  jo.towards = tri.plane_normal;  // the probing side: +z of the best-fit plane (either frame)
  jo.Validate();
  if (o.probe_radius_mm > 0) {
    points = metrology::CompensateProbeWithJetNormals(points, o.probe_radius_mm, jo);
    mesh.vertices = points.points;
  }
  const std::vector<SurfaceCurvature> curv = metrology::JetCurvature(points.points, jo);
  SurfacePowerMap f{"measured", std::move(mesh), {}, {}, {}, {}, {}, {}};
  for (const SurfaceCurvature& c : curv) AddPower(f, c, o.refractive_index, true);
  LogInfo("measurement ", points.source_path, ": ", points.size(), " points, ",
          f.mesh.NumTriangles(), " triangles, jet k = ", jo.k, ", degree ", jo.fitting_degree,
          design_from_machine ? ", design frame" : ", machine frame");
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

const std::vector<MapKind>& MapKinds() {
  static const std::vector<MapKind> kinds = {
      {CurvatureMapSelection::kMeanSphere, "mean_sphere", "mean sphere", "D",
       &SurfacePowerMap::mean_sphere_dpt, false},
      {CurvatureMapSelection::kCylinder, "cylinder", "cylinder", "D",
       &SurfacePowerMap::cylinder_dpt, true},
      {CurvatureMapSelection::kGaussian, "gauss", "Gaussian curvature", "1/m^2",
       &SurfacePowerMap::gaussian_per_m2, false}};
  return kinds;
}

// The xy box of a field's vertices that have a value (an aperture leaves the rim out).
Aabb FiniteBounds(const Mesh& mesh, const std::vector<double>& values) {
  Aabb box;
  for (size_t i = 0; i < mesh.NumVertices(); ++i)
    if (std::isfinite(values[i])) box.Extend(mesh.vertices[i]);
  return box;
}

// The map as drawn: only the triangles with three values, and two vertices of no triangle (value
// NaN) at the corners of `frame`. A map panel is drawn over its mesh's bounds (reports::MapPanel),
// so maps drawn this way over one frame share the area of the plane and the pixels per mm.
struct FramedMap {
  Mesh mesh;
  std::vector<double> values;
};
FramedMap Framed(const Mesh& mesh, const std::vector<double>& values, const Aabb& frame) {
  FramedMap f;
  std::vector<int64_t> index(mesh.NumVertices(), -1);
  for (const auto& t : mesh.triangles) {
    if (!std::isfinite(values[t[0]]) || !std::isfinite(values[t[1]]) ||
        !std::isfinite(values[t[2]]))
      continue;
    std::array<uint32_t, 3> u{};
    for (int k = 0; k < 3; ++k) {
      if (index[t[k]] < 0) {
        index[t[k]] = static_cast<int64_t>(f.mesh.vertices.size());
        f.mesh.vertices.push_back(mesh.vertices[t[k]]);
        f.values.push_back(values[t[k]]);
      }
      u[k] = static_cast<uint32_t>(index[t[k]]);
    }
    f.mesh.triangles.push_back(u);
  }
  if (!frame.Empty())
    for (const Vec3& corner : {frame.min, frame.max}) {
      f.mesh.vertices.push_back(corner);
      f.values.push_back(std::numeric_limits<double>::quiet_NaN());
    }
  return f;
}

std::string Figure(double v) { return Str(std::round(v * 1000) / 1000); }

// "measured: 14 of 2821 values (true range 5.71 .. 6.35 D)"; "" when nothing is clipped.
std::string ClippedText(const ClippedValues& c, const std::string& unit) {
  if (c.below + c.above == 0) return "";
  return Str(c.label, ": ", c.below + c.above, " of ", c.finite, " values (", c.below,
             " below, ", c.above, " above; true range ", Figure(c.min), " .. ", Figure(c.max), " ",
             unit, ")");
}

// The header of a map page: index, iso-lines and the shared scale; the frame; what is clipped.
std::vector<std::string> HeaderLines(const CurvatureMapScale& scale,
                                     const CurvatureMapsResult& result,
                                     const CurvatureMapsOptions& options) {
  std::vector<std::string> lines;
  lines.push_back(Str("refractive index ", options.refractive_index, "; ",
                      scale.unit == "D" && options.iso_step_dpt > 0
                          ? Str("iso-lines every ", options.iso_step_dpt, " D; ")
                          : "",
                      result.fields.size() > 1 ? "one colour scale for both maps: " : "scale ",
                      Figure(scale.range.min), " .. ", Figure(scale.range.max), " ", scale.unit,
                      result.fields.size() > 1 ? "; both drawn over the same area" : ""));
  if (result.registration)
    lines.push_back(Str("measurement registered to the design as 'lensqc check' does (residual "
                        "RMS ", Figure(result.registration->residual_rms_um), " \u00b5m; ",
                        TwistText(*result.registration), "): both maps in the design frame"));
  bool any = false;
  for (const ClippedValues& c : scale.clipped)
    if (const std::string text = ClippedText(c, scale.unit); !text.empty()) {
      lines.push_back("beyond the colour scale, drawn in its end colours: " + text);
      any = true;
    }
  if (!any) lines.push_back("no value is beyond the colour scale");
  return lines;
}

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
  if (map_px < 300 || map_px > 2000)
    throw InvalidInputError(Str("map size must be 300 to 2000 px, got ", map_px));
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
  if (!options.measured_path.empty()) {
    if (!options.design_path.empty() && options.register_measurement)
      r.registration = RegisterToDesign(options);
    r.fields.push_back(MeasuredPower(
        options, r.registration ? std::optional<Rigid3d>(r.registration->design_from_measurement)
                                : std::nullopt,
        r.registration ? r.registration->is_outlier : std::vector<uint8_t>{}));
  }
  return r;
}

std::vector<CurvatureMapScale> CurvatureMapScales(const CurvatureMapsResult& result,
                                                  const CurvatureMapsOptions& options) {
  std::vector<CurvatureMapScale> scales;
  for (const MapKind& kind : MapKinds()) {
    if (options.maps != CurvatureMapSelection::kAll && options.maps != kind.selection) continue;
    std::vector<const std::vector<double>*> all;
    for (const SurfacePowerMap& f : result.fields) all.push_back(&(f.*kind.values));
    CurvatureMapScale s{kind.file, kind.title, kind.unit,
                        reports::CommonRange(all, 0.5, false, kind.unit == "D" ? 0.25 : 1.0), {}};
    if (kind.from_zero) s.range.min = 0.0;
    for (const SurfacePowerMap& f : result.fields) {
      const FiniteSpan span = FiniteSpanOf(f.*kind.values);
      const reports::RangeClipping k = reports::ClippingOf(f.*kind.values, s.range);
      s.clipped.push_back({f.label, static_cast<size_t>(k.finite), static_cast<size_t>(k.below),
                           static_cast<size_t>(k.above), span.min, span.max});
    }
    scales.push_back(std::move(s));
  }
  return scales;
}

CurvatureMapsWritten WriteCurvatureMaps(const CurvatureMapsResult& result,
                                        const CurvatureMapsOptions& options,
                                        const std::filesystem::path& out_dir) {
  EnsureDirectory(out_dir);
  CurvatureMapsWritten written;
  written.scales = CurvatureMapScales(result, options);
  for (const CurvatureMapScale& scale : written.scales) {
    const MapKind& kind = *std::find_if(MapKinds().begin(), MapKinds().end(),
                                        [&](const MapKind& k) { return k.file == scale.file; });
    // Both maps over one area: the union of the places either has a value.
    Aabb frame;
    for (const SurfacePowerMap& f : result.fields)
      frame.Extend(FiniteBounds(f.mesh, f.*kind.values));
    std::vector<FramedMap> framed;
    for (const SurfacePowerMap& f : result.fields)
      framed.push_back(Framed(f.mesh, f.*kind.values, frame));
    reports::Page page;
    page.title = "lensqc curvature: " + kind.title;
    page.header_lines = HeaderLines(scale, result, options);
    page.columns = static_cast<int>(result.fields.size());
    page.panel_px = options.map_px;
    for (size_t i = 0; i < result.fields.size(); ++i) {
      const SurfacePowerMap& f = result.fields[i];
      reports::MapPanel panel;
      panel.title = f.label == "design" ? "design (design frame)"
                    : result.registration ? "measured (registered: design frame)"
                                          : "measured (machine frame)";
      panel.unit = kind.unit;
      panel.mesh = &framed[i].mesh;
      panel.values = framed[i].values;
      panel.range = scale.range;
      panel.palette = reports::Palette::kViridis;
      panel.iso_step = kind.unit == "D" ? options.iso_step_dpt : 0.0;
      page.panels.push_back(std::move(panel));
    }
    for (const ClippedValues& c : scale.clipped)
      if (const std::string text = ClippedText(c, scale.unit); !text.empty())
        LogInfo(kind.title, " map: colour scale ", Figure(scale.range.min), " .. ",
                Figure(scale.range.max), " ", scale.unit, "; beyond it, drawn in its end colours: ",
                text);
    written.files.push_back(out_dir / (kind.file + ".png"));
    reports::WritePagePng(page, written.files.back());
  }
  for (const SurfacePowerMap& f : result.fields) {
    written.files.push_back(out_dir / (f.label + "_power.csv"));
    WriteValues(f, written.files.back());
  }
  return written;
}

}  // namespace lensqc::qc
