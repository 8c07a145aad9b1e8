#include "qc/check/curvature_maps.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/power.h"
#include "core/statistics.h"
#include "metrology/deviation_field.h"
#include "metrology/jet_curvature.h"
#include "metrology/probe.h"
#include "metrology/triangulate.h"
#include "qc/lens/reference_points.h"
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
  // [0, 180): an axis a hair under 180 (a direction's rounding) is 0, as the CSV's 10 digits
  // would otherwise print it as 180.
  const double axis = p.axis_deg >= 180.0 - 1e-7 ? 0.0 : p.axis_deg;
  f.mean_sphere_dpt.push_back(valid ? p.mean_sphere_dpt : nan);
  f.cylinder_dpt.push_back(valid ? p.cylinder_dpt : nan);
  f.axis_deg.push_back(valid ? axis : nan);
  f.gaussian_per_m2.push_back(valid ? p.gaussian_per_m2 : nan);
  f.k1_per_m.push_back(valid ? c.k1 * 1e3 : nan);
  f.k2_per_m.push_back(valid ? c.k2 * 1e3 : nan);
}

// No axis where the cylinder is at or below the map's noise: there the axis is the noise's.
void DropNoiseAxes(SurfacePowerMap& f) {
  for (size_t i = 0; i < f.axis_deg.size(); ++i)
    if (!(f.cylinder_dpt[i] > f.axis_noise_dpt)) f.axis_deg[i] = std::numeric_limits<double>::quiet_NaN();
}

// The (u, v) whose point lies over (x, y): Newton on the surface's x and y from `uv`; nullopt when
// it does not converge to 1e-9 mm inside the face (the node is off the face).
std::optional<Vec2> ParameterOver(const ExactSurface& surface, const Vec2& xy, Vec2 uv) {
  const UvBox box = surface.Domain();
  for (int iteration = 0; iteration < 30; ++iteration) {
    const SurfacePoint p = surface.Evaluate(uv);
    const Vec2 miss = p.position.head<2>() - xy;
    if (miss.norm() < 1e-9) return surface.Contains(uv) ? std::optional<Vec2>(uv) : std::nullopt;
    Eigen::Matrix2d j;
    j << p.du.x(), p.dv.x(), p.du.y(), p.dv.y();
    if (!(std::abs(j.determinant()) > 1e-14)) return std::nullopt;
    uv = box.Clamp(uv - j.inverse() * miss);  // off the face: stays on its edge, never converges
  }
  return std::nullopt;
}

// The outline of the face in the plane: its parameter box's edges, 256 points each.
std::vector<Vec2> FaceOutline(const ExactSurface& surface) {
  const UvBox b = surface.Domain();
  std::vector<Vec2> out;
  const Vec2 corners[] = {b.min, Vec2(b.max.x(), b.min.y()), b.max, Vec2(b.min.x(), b.max.y())};
  for (int e = 0; e < 4; ++e)
    for (int i = 0; i < 256; ++i) {
      const Vec2 uv = corners[e] + (corners[(e + 1) % 4] - corners[e]) * (i / 256.0);
      out.push_back(surface.Evaluate(uv).position.head<2>());
    }
  return out;
}

SurfacePowerMap DesignPower(const CurvatureMapsOptions& o) {
  const nurbs::Design d = nurbs::ReadDesign(o.design_path, o.design);
  const ExactSurface& surface = *d.surface;
  const double step = o.design_grid_mm, radius = 0.5 * o.design_aperture_mm;
  // Nodes at whole multiples of the step over the face's box, or the aperture's and one step
  // beyond it (so that the map is drawn to the aperture's edge).
  const Aabb bounds = surface.Bounds();
  const double x0 = radius > 0 ? -radius - step : bounds.min.x(), x1 = radius > 0 ? radius + step : bounds.max.x();
  const double y0 = radius > 0 ? -radius - step : bounds.min.y(), y1 = radius > 0 ? radius + step : bounds.max.y();
  const int i0 = static_cast<int>(std::floor(x0 / step)), i1 = static_cast<int>(std::ceil(x1 / step));
  const int j0 = static_cast<int>(std::floor(y0 / step)), j1 = static_cast<int>(std::ceil(y1 / step));
  const int nx = i1 - i0 + 1, ny = j1 - j0 + 1;
  std::vector<Vec3> queries;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i)
      queries.emplace_back((i0 + i) * step, (j0 + j) * step, bounds.Center().z());
  const std::vector<FootPoint> seeds = surface.ProjectAll(queries);
  std::vector<std::optional<Vec2>> uv(queries.size());
  ParallelFor(queries.size(), [&](size_t begin, size_t end) {
    for (size_t k = begin; k < end; ++k) uv[k] = ParameterOver(surface, queries[k].head<2>(), seeds[k].uv);
  });
  SurfacePowerMap f{"design", {}, {}, {}, {}, {}, {}, {}};
  f.grid_mm = step;
  std::vector<int64_t> vertex(queries.size(), -1);
  for (size_t k = 0; k < queries.size(); ++k) {
    if (!uv[k]) continue;
    const Vec3 at = surface.Evaluate(*uv[k]).position;
    // Beyond the aperture's edge by more than a cell's diagonal: not drawn.
    if (radius > 0 && at.head<2>().norm() > radius + 1.5 * step) continue;
    vertex[k] = static_cast<int64_t>(f.mesh.vertices.size());
    f.mesh.vertices.push_back(at);
    f.inside.push_back(radius <= 0 || at.head<2>().norm() <= radius);
    AddPower(f, surface.Curvature(*uv[k]), o.refractive_index, true);
  }
  // Two triangles a cell, or the one of three nodes where the fourth is off the face.
  for (int j = 0; j + 1 < ny; ++j)
    for (int i = 0; i + 1 < nx; ++i) {
      const int64_t a = vertex[j * nx + i], b = vertex[j * nx + i + 1],
                    c = vertex[(j + 1) * nx + i + 1], e = vertex[(j + 1) * nx + i];
      auto add = [&](int64_t p, int64_t q, int64_t r) {
        if (p >= 0 && q >= 0 && r >= 0)
          f.mesh.triangles.push_back({static_cast<uint32_t>(p), static_cast<uint32_t>(q),
                                      static_cast<uint32_t>(r)});
      };
      if (a >= 0 && b >= 0 && c >= 0 && e >= 0) {
        add(a, b, c), add(a, c, e);
      } else {
        add(a, b, c), add(a, b, e), add(a, c, e), add(b, c, e);
      }
    }
  if (radius > 0)
    for (int k = 0; k < 720; ++k)
      f.outline_mm.emplace_back(radius * std::cos(k * M_PI / 360), radius * std::sin(k * M_PI / 360));
  else
    f.outline_mm = FaceOutline(surface);
  f.axis_noise_dpt = kAxisLeastCylinderDpt;
  DropNoiseAxes(f);
  LogInfo("design ", d.path.string(), " face ", d.face_index, ": exact surface on a ", step,
          " mm grid, ", std::count(f.inside.begin(), f.inside.end(), uint8_t{1}), " nodes",
          radius > 0 ? Str(" inside the ", o.design_aperture_mm, " mm aperture") : std::string());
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
  f.axis_noise_dpt = MeasuredAxisNoiseDpt(f.mesh, f.cylinder_dpt, f.axis_deg);
  DropNoiseAxes(f);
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
    if (!f.inside.empty() && !f.inside[i]) continue;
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
  std::string fields;
  for (const SurfacePowerMap& f : result.fields)
    fields += Str(fields.empty() ? "" : "; ", f.label,
                  f.grid_mm > 0 ? Str(": the exact surface on a ", f.grid_mm,
                                      " mm grid, drawn to its edge exactly")
                                : std::string(": jet fits at the points"),
                  scale.file == "cylinder"
                      ? Str(", no axis where the cylinder is ", Figure(f.axis_noise_dpt),
                            " D or less (", f.grid_mm > 0 ? "least count" : "its noise", ")")
                      : std::string());
  lines.push_back(fields);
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
  if (!(design_grid_mm >= 0.05 && design_grid_mm <= 5))
    throw InvalidInputError(Str("design grid step must be 0.05 to 5 mm, got ", design_grid_mm));
  if (!(scale_clip_percent >= 0 && scale_clip_percent <= 10))
    throw InvalidInputError(
        Str("colour scale clip must be 0 to 10 %, got ", scale_clip_percent));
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

double MeasuredAxisNoiseDpt(const Mesh& mesh, const std::vector<double>& cylinder_dpt,
                            const std::vector<double>& axis_deg) {
  // The power vector's astigmatic components (J0, J45) = -C/2 (cos 2a, sin 2a) per point, their
  // differences along every edge: two points' noise each, so sigma is theirs over sqrt 2.
  auto j = [&](size_t i) {
    const double a = 2 * axis_deg[i] * M_PI / 180, h = -0.5 * cylinder_dpt[i];
    return Vec2(h * std::cos(a), h * std::sin(a));
  };
  std::vector<double> differences;
  for (const auto& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) {
      const size_t a = t[k], b = t[(k + 1) % 3];
      if (a >= cylinder_dpt.size() || b >= cylinder_dpt.size() || !std::isfinite(cylinder_dpt[a]) ||
          !std::isfinite(cylinder_dpt[b]) || !std::isfinite(axis_deg[a]) || !std::isfinite(axis_deg[b]))
        continue;
      const Vec2 d = j(a) - j(b);
      differences.push_back(d.x());
      differences.push_back(d.y());
    }
  if (differences.size() < 8) return kAxisLeastCylinderDpt;
  const double sigma_j = MadSigma(differences) / std::sqrt(2.0);
  // |J| of noise alone is Rayleigh(sigma_j): its 95th percentile sigma_j sqrt(-2 ln 0.05); C = 2|J|.
  return std::max(kAxisLeastCylinderDpt, 2 * sigma_j * std::sqrt(-2 * std::log(0.05)));
}

namespace {

// The measured map (in the design frame) clipped to the design map's outline, as the design map
// is: a vertex inside the outline is `inside` (the CSV's rows); the values of a vertex that is in
// no triangle with a vertex inside become NaN, so that the map is drawn up to the outline, where
// the page clips it exactly (reports::MapPanel::clip_mm), and no further.
void ClipToOutline(SurfacePowerMap& f, const std::vector<Vec2>& outline_mm) {
  f.outline_mm = outline_mm;
  f.inside.assign(f.mesh.NumVertices(), 0);
  for (size_t i = 0; i < f.mesh.NumVertices(); ++i)
    f.inside[i] = metrology::InsidePolygon(outline_mm, f.mesh.vertices[i].head<2>());
  std::vector<uint8_t> drawn(f.inside);
  for (const auto& t : f.mesh.triangles)
    if (f.inside[t[0]] || f.inside[t[1]] || f.inside[t[2]])
      for (uint32_t v : t) drawn[v] = 1;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  size_t left_out = 0;
  for (size_t i = 0; i < drawn.size(); ++i) {
    if (drawn[i]) continue;
    ++left_out;
    for (std::vector<double>* v : {&f.mean_sphere_dpt, &f.cylinder_dpt, &f.axis_deg,
                                   &f.gaussian_per_m2, &f.k1_per_m, &f.k2_per_m})
      (*v)[i] = nan;
  }
  LogInfo("measured map: clipped to the design map's outline, ",
          std::count(f.inside.begin(), f.inside.end(), uint8_t{1}), " points inside, ", left_out,
          " beyond it left out");
}

}  // namespace

FiniteSpan FiniteSpanOf(const std::vector<double>& values) {
  FiniteSpan s{INFINITY, -INFINITY};
  for (double x : values)
    if (std::isfinite(x)) s.min = std::min(s.min, x), s.max = std::max(s.max, x);
  return s;
}

CurvatureMapsResult ComputeCurvatureMaps(const CurvatureMapsOptions& options) {
  options.Validate();
  CurvatureMapsResult r;
  if (!options.reference_points_path.empty())
    r.reference_points = ReadReferencePoints(options.reference_points_path).Named();
  if (!options.design_path.empty()) r.fields.push_back(DesignPower(options));
  if (!options.measured_path.empty()) {
    if (!options.design_path.empty() && options.register_measurement)
      r.registration = RegisterToDesign(options);
    r.fields.push_back(MeasuredPower(
        options, r.registration ? std::optional<Rigid3d>(r.registration->design_from_measurement)
                                : std::nullopt,
        r.registration ? r.registration->is_outlier : std::vector<uint8_t>{}));
    // In the design frame the measured map is drawn inside the design map's outline too.
    if (r.registration && r.fields.front().label == "design" &&
        r.fields.front().outline_mm.size() >= 3)
      ClipToOutline(r.fields.back(), r.fields.front().outline_mm);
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
                        reports::CommonRange(all, options.scale_clip_percent, false,
                                             kind.unit == "D" ? 0.25 : 1.0),
                        {}};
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
      panel.clip_mm = f.outline_mm;
      panel.clip_fill_mm = f.grid_mm;
      panel.mm_axes = true;
      for (const auto& [name, xy] : result.reference_points)
        panel.points.push_back({name, xy, 0.0, 0.0});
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
