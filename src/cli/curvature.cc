// lensqc curvature: colour-coded curvature and surface-power maps of a design (analytic curvature
// of the exact surface) and/or a measurement (jet fitting over the triangulated points). The work
// is qc::ComputeCurvatureMaps and qc::WriteCurvatureMaps; this file only parses the options.
#include <cmath>
#include <iomanip>
#include <limits>
#include <iostream>

#include "cli/commands.h"
#include "cli/common.h"
#include "core/power.h"
#include "metrology/point_set_io.h"
#include "metrology/point_file_settings.h"
#include "qc/check/curvature_maps.h"
#include "qc/check/tessellation_cache.h"

namespace lensqc::cli {
namespace {

qc::CurvatureMapSelection ParseMapSelection(const std::string& which) {
  if (which == "all") return qc::CurvatureMapSelection::kAll;
  if (which == "mean") return qc::CurvatureMapSelection::kMeanSphere;
  if (which == "cylinder") return qc::CurvatureMapSelection::kCylinder;
  if (which == "gauss") return qc::CurvatureMapSelection::kGaussian;
  throw UsageError("option --map: expected mean, cylinder, gauss or all");
}

}  // namespace

int RunCurvature(const std::vector<std::string>& argv) {
  Args args("curvature",
            "Curvature visualisation: maps of mean sphere, cylinder and Gaussian curvature of a\n"
            "design (the exact surface on a regular grid) and/or a measurement (jet fitting),\n"
            "with iso-lines, mm axes and any reference points, as PNG; the values per grid node\n"
            "or point as CSV. With both, the measurement is first registered\n"
            "to the design as 'lensqc check' does (unless --no-register), so that both maps are\n"
            "in the design frame, over the same area and on one colour scale; the page and the\n"
            "log say how many values the scale clips and their true range.\n"
            "Surface power uses S = (n-1) H, C = (n-1) |k1-k2|, curvatures in 1/m.");
  args.Option("design", "FILE", "STEP or IGES design")
      .Option("face", "K", "force face K (0-based) instead of the selection rule")
      .Option("measured", "FILE", "measured points (.xyz, .csv, .ply)")
      .Option("units", "U", "unit of the measured coordinates: um, mm or m", "mm")
      .Option("probe-radius-mm", "MM",
              "probe ball radius to compensate (0: surface points; auto: the point file's "
              "probe_radius_mm comment, else 0)",
              "auto")
      .Alias("probe-radius", "probe-radius-mm")
      .Option("refractive-index", "N",
              "refractive index (1.5, 1.53, 1.586, 1.6, 1.67, 1.74 or any; auto: the point "
              "file's refractive_index comment, else 1.5)",
              "auto")
      .Alias("index", "refractive-index")
      .Option("map", "M", "mean, cylinder, gauss or all", "all")
      .Option("iso-step", "D", "iso-line step of the power maps in dioptres (0: none)", "0.25")
      .Option("aperture-mm", "D", "limit the design map to this diameter (0: whole face)", "0")
      .Option("grid-mm", "S",
              "step of the regular x, y grid the exact design is evaluated on (0.05..5 mm)", "0.5")
      .Option("scale-clip-percent", "P",
              "percent of the values each colour scale leaves out at each end (0: the data's own "
              "range; 0..10)",
              "0")
      .Option("reference-points", "FILE",
              "JSON {\"DRP\": [x, y], ...} (mm, design frame) of points marked on the maps")
      .Option("k", "K", "jet fitting: neighbours per fit", "25")
      .Option("degree", "D", "jet fitting: polynomial degree", "2")
      .Flag("no-register",
            "keep the measured map in the machine frame (no registration to the design)")
      .Option("map-px", "N", "size of each map's cell in the PNG pages, pixels (300..2000)", "800")
      .Option("cache-dir", "DIR",
              "folder of the registration's design tessellations, as for 'lensqc check'",
              qc::DefaultTessellationCacheDir().string())
      .Flag("no-cache", "neither read nor write the tessellation cache folder")
      .Option("out", "DIR", "output folder (created)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  if (!args.Has("design") && !args.Has("measured"))
    throw UsageError("curvature needs --design FILE and/or --measured FILE");
  if (!args.Has("out")) throw UsageError("curvature needs --out DIR");
  qc::CurvatureMapsOptions o;
  if (args.Has("design")) {
    o.design_path = args.Get("design");
    o.design = DesignOptionsFrom(args);
    o.design_grid_mm = args.GetDouble("grid-mm");
    if (!(o.design_grid_mm >= 0.05 && o.design_grid_mm <= 5))
      throw UsageError("option --grid-mm must be 0.05 to 5 mm");
    o.design_aperture_mm = args.GetDouble("aperture-mm");
  }
  // What the point file declares (`# probe_radius_mm=1 refractive_index=1.53`) fills an auto
  // radius or index, by the rule of `check`.
  const auto given = [&](const std::string& name) {
    return args.Get(name) == "auto" ? std::numeric_limits<double>::quiet_NaN()
                                    : args.GetDouble(name);
  };
  metrology::PointFileSettings settings;
  if (args.Has("measured")) {
    o.measured_path = args.Get("measured");
    settings = metrology::ReadPointFileSettings(o.measured_path);
    o.read.unit = metrology::ParseLengthUnit(args.Get("units"));
    o.jet_k = args.GetInt("k");
    o.jet_degree = args.GetInt("degree");
  }
  const double given_radius_mm = given("probe-radius-mm"), given_index = given("refractive-index");
  const metrology::PointFileValues values = metrology::ResolvePointFileValues(
      given_radius_mm, given_index, settings, o.measured_path.filename().string());
  if (args.Has("measured")) {
    o.probe_radius_given = !std::isnan(given_radius_mm);
    o.probe_radius_mm = values.probe_radius_mm;
    if (o.probe_radius_mm < 0)
      throw UsageError("option " + args.Typed("probe-radius-mm") + " must not be negative");
  }
  o.refractive_index_given = !std::isnan(given_index);
  o.refractive_index = values.refractive_index;
  ValidateRefractiveIndex(o.refractive_index);
  o.iso_step_dpt = args.GetDouble("iso-step");
  if (o.iso_step_dpt < 0) throw UsageError("option --iso-step must not be negative");
  o.maps = ParseMapSelection(args.Get("map"));
  o.scale_clip_percent = args.GetDouble("scale-clip-percent");
  if (!(o.scale_clip_percent >= 0 && o.scale_clip_percent <= 10))
    throw UsageError("option --scale-clip-percent must be 0 to 10");
  if (args.Has("reference-points")) o.reference_points_path = args.Get("reference-points");
  o.register_measurement = !args.GetFlag("no-register");
  o.map_px = args.GetInt("map-px");
  // The registration's depth-buffer tessellations: where `lensqc check` keeps them.
  if (!args.GetFlag("no-cache")) o.tessellation_cache_dir = args.Get("cache-dir");

  const qc::CurvatureMapsResult result = qc::ComputeCurvatureMaps(o);
  const std::filesystem::path out = args.Get("out");
  const qc::CurvatureMapsWritten written = qc::WriteCurvatureMaps(result, o, out);
  std::cout << std::fixed << std::setprecision(3);
  if (result.registration)
    std::cout << "measured registered to the design: residual RMS "
              << result.registration->residual_rms_um << " um, "
              << qc::TwistText(*result.registration) << "\n";
  for (const qc::SurfacePowerMap& f : result.fields) {
    const qc::FiniteSpan sphere = qc::FiniteSpanOf(f.mean_sphere_dpt);
    const qc::FiniteSpan cylinder = qc::FiniteSpanOf(f.cylinder_dpt);
    std::cout << f.label << ": mean sphere " << sphere.min << " .. " << sphere.max
              << " D, cylinder " << cylinder.min << " .. " << cylinder.max << " D ("
              << f.mesh.NumVertices() << " values)\n";
  }
  for (const qc::CurvatureMapScale& scale : written.scales) {
    std::cout << scale.title << " map: colour scale " << scale.range.min << " .. "
              << scale.range.max << " " << scale.unit;
    for (const qc::ClippedValues& c : scale.clipped)
      std::cout << "; " << c.label << " " << c.below + c.above << " of " << c.finite
                << " values beyond it";
    std::cout << "\n";
  }
  std::cout << "maps and values written to " << out.string() << "\n";
  return kExitOk;
}

}  // namespace lensqc::cli
