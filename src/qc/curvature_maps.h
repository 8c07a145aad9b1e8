// Curvature and surface-power maps of a design (analytic curvature of the exact surface) and/or a
// measurement (probe compensation, triangulation and jet fitting): the pipeline behind
// `lensqc curvature`, with its PNG and CSV writer.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "metrology/point_set_io.h"
#include "nurbs/design.h"

namespace lensqc::qc {

enum class CurvatureMapSelection { kAll, kMeanSphere, kCylinder, kGaussian };

struct CurvatureMapsOptions {
  std::filesystem::path design_path;     // STEP or IGES design; empty: no design map
  nurbs::DesignReadOptions design;       // face selection of the design
  double design_chord_mm = 0.005;        // tessellation chord of the design map (> 0)
  double design_aperture_mm = 0;         // design map limited to this diameter (0: whole face)
  std::filesystem::path measured_path;   // measured points (.xyz, .csv, .ply); empty: none
  metrology::PointSetReadOptions read;   // how the measured file is read (unit, columns)
  double probe_radius_mm = 0;            // probe ball radius compensated before the fit (>= 0)
  int jet_k = 25;                        // jet fitting: neighbours per fit
  int jet_degree = 2;                    // jet fitting: polynomial degree
  double refractive_index = 1.5;         // surface power uses S = (n-1) H, C = (n-1) |k1-k2|
  CurvatureMapSelection maps = CurvatureMapSelection::kAll;  // which PNG maps to write
  double iso_step_dpt = 0.25;            // iso-line step of the power maps (0: none)

  // Throws InvalidInputError naming the field if a value is out of range or neither surface is
  // given.
  void Validate() const;
};

// One surface's power per mesh vertex (NaN outside the design aperture). Not the check's
// PowerField (check_stages.h): two types of one name in one namespace break the one-definition rule.
struct SurfacePowerMap {
  std::string label;  // "design" or "measured"
  Mesh mesh;          // map geometry (design frame or measurement frame)
  std::vector<double> mean_sphere_dpt, cylinder_dpt, axis_deg, gaussian_per_m2, k1_per_m, k2_per_m;
};

struct CurvatureMapsResult {
  std::vector<SurfacePowerMap> fields;  // the design first when given, then the measurement
};

// The smallest and largest finite value of `values` (+inf, -inf when none is finite).
struct FiniteSpan {
  double min = 0, max = 0;
};
FiniteSpan FiniteSpanOf(const std::vector<double>& values);

// Reads the design and/or the measurement and computes their power fields. Throws
// InvalidInputError for invalid options or input, IoError for unreadable files.
CurvatureMapsResult ComputeCurvatureMaps(const CurvatureMapsOptions& options);

// Writes the selected maps as PNG (mean_sphere.png, cylinder.png, gauss.png: one panel per field
// on a common colour scale) and each field's values as <label>_power.csv into `out_dir`
// (created). Returns the files written.
std::vector<std::filesystem::path> WriteCurvatureMaps(const CurvatureMapsResult& result,
                                                      const CurvatureMapsOptions& options,
                                                      const std::filesystem::path& out_dir);

}  // namespace lensqc::qc
