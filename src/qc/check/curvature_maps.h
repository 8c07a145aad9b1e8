// Curvature and surface-power maps of a design (analytic curvature of the exact surface) and/or a
// measurement (probe compensation, triangulation and jet fitting): the pipeline behind
// `lensqc curvature`, with its PNG and CSV writer. With both, the measurement is first registered
// to the design as `lensqc check` registers it (RunCheck), so that both maps are in the design
// frame, drawn over the same area on one colour scale; what the scale clips is said.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/rigid3.h"
#include "metrology/point_set_io.h"
#include "nurbs/design.h"
#include "reports/colormap.h"

namespace lensqc::qc {

enum class CurvatureMapSelection { kAll, kMeanSphere, kCylinder, kGaussian };

struct CurvatureMapsOptions {
  std::filesystem::path design_path;     // STEP or IGES design; empty: no design map
  nurbs::DesignReadOptions design;       // face selection of the design
  // The design map: the exact surface evaluated on a regular grid of this step in x and y
  // (design frame, a node at the axis), in (0.05, 5] mm.
  double design_grid_mm = 0.5;
  // The design map limited to this diameter, its edge drawn exactly (0: the whole face).
  double design_aperture_mm = 0;
  // Percent of the values each colour scale leaves out at each end, in [0, 10]: 0 scales to the
  // data (every value on the scale); more keeps a few wild jet fits from washing out a map.
  double scale_clip_percent = 0;
  // Reference points marked on the maps (JSON as for `lensqc check --reference-points`); empty:
  // none.
  std::filesystem::path reference_points_path;
  std::filesystem::path measured_path;   // measured points (.xyz, .csv, .ply); empty: none
  metrology::PointSetReadOptions read;   // how the measured file is read (unit, columns)
  double probe_radius_mm = 0;            // probe ball radius compensated before the fit (>= 0)
  int jet_k = 25;                        // jet fitting: neighbours per fit
  int jet_degree = 2;                    // jet fitting: polynomial degree
  double refractive_index = 1.5;         // surface power uses S = (n-1) H, C = (n-1) |k1-k2|
  // Whether probe_radius_mm and refractive_index were given (true) or resolved from the point
  // file's settings comment or the default (`auto`, false): the registration's check then
  // resolves them itself, the same way, so that its log says where they came from.
  bool probe_radius_given = true;
  bool refractive_index_given = true;
  CurvatureMapSelection maps = CurvatureMapSelection::kAll;  // which PNG maps to write
  double iso_step_dpt = 0.25;            // iso-line step of the power maps (0: none)
  // With a design and a measurement: register the measurement to the design as `lensqc check`
  // does, so that the measured map is in the design frame; false: it stays in the machine frame.
  bool register_measurement = true;
  // Where the registration's depth-buffer tessellations are kept (CheckOptions); empty: memory.
  std::filesystem::path tessellation_cache_dir;
  int map_px = 800;                      // width and height of one map's cell in the PNG pages
                                         // (300..2000)

  // Throws InvalidInputError naming the field if a value is out of range or neither surface is
  // given.
  void Validate() const;
};

// One surface's power per mesh vertex (NaN outside the design aperture). Not the check's
// PowerField (check_stages.h): two types of one name in one namespace break the one-definition rule.
struct SurfacePowerMap {
  std::string label;  // "design" or "measured"
  Mesh mesh;          // map geometry (design frame or measurement frame)
  // axis_deg in [0, 180), NaN where the cylinder is at or below `axis_noise_dpt` (no axis there).
  std::vector<double> mean_sphere_dpt, cylinder_dpt, axis_deg, gaussian_per_m2, k1_per_m, k2_per_m;
  // Per vertex: inside the map's area (the aperture). A design grid keeps one ring of nodes beyond
  // the aperture so that the map is drawn up to its edge; they are left out of the CSV. Empty: all.
  std::vector<uint8_t> inside{};
  // The outline the map is drawn inside exactly (mm; the aperture's circle, or the face's edge);
  // empty: the mesh's own edge.
  std::vector<Vec2> outline_mm{};
  double grid_mm = 0;          // the design grid's step (0: a measurement's points)
  double axis_noise_dpt = 0;   // the cylinder below which the map gives no axis (its noise)
};

// How the measurement was registered to the design (RunCheck's final least-squares fit).
struct CurvatureRegistration {
  Rigid3d design_from_measurement;  // x_in_design = this * x_in_machine
  double residual_rms_um = 0;       // RMS distance of the used points to the design after the fit
  double rotation_about_axis_deg = 0;  // the lens's twist on the machine about the design axis
  size_t points_used = 0;           // points the fit used (outliers and off-design left out)
  // Directions of the pose the design's surface does not determine (a sphere's three rotations,
  // a rotationally symmetric design's twist), held by the fit, in words; a map does not change
  // along them (they are symmetries), but the twist above means nothing then.
  std::vector<std::string> undetermined;
  // The check's gross outliers, one flag per point of the file (as read): left out of the
  // measured map, as the check's own power maps leave them out.
  std::vector<uint8_t> is_outlier;
  size_t outliers = 0;
};

// How the lens lay on the machine, in words: "lens rotated 12.003° about the design axis on the
// machine", or, when the design leaves directions of the pose undetermined (where the fit held
// the twist means nothing), how many.
std::string TwistText(const CurvatureRegistration& registration);

struct CurvatureMapsResult {
  std::vector<SurfacePowerMap> fields;  // the design first when given, then the measurement
  std::optional<CurvatureRegistration> registration;  // set when the measurement was registered
  std::vector<std::pair<std::string, Vec2>> reference_points;  // marked on the maps ("DRP", xy)
};

// The least cylinder a map gives an axis for: a design's is exact (0.01 D, a lensmeter's least
// count); a measurement's is what its jet fits read on noise alone, 95 % of the time: the
// power-vector components' scatter between neighbouring points (median absolute difference over
// the mesh's edges, as 1 sigma of one point) as a Rayleigh cylinder's 95th percentile, at least
// 0.01 D.
inline constexpr double kAxisLeastCylinderDpt = 0.01;
double MeasuredAxisNoiseDpt(const Mesh& mesh, const std::vector<double>& cylinder_dpt,
                            const std::vector<double>& axis_deg);

// The smallest and largest finite value of `values` (+inf, -inf when none is finite).
struct FiniteSpan {
  double min = 0, max = 0;
};
FiniteSpan FiniteSpanOf(const std::vector<double>& values);

// Reads the design and/or the measurement and computes their power fields; with both (and
// register_measurement) the measurement is registered first and its map is in the design frame.
// Throws InvalidInputError for invalid options or input (a measurement that cannot be registered
// to the design, with the check's reason), IoError for unreadable files.
CurvatureMapsResult ComputeCurvatureMaps(const CurvatureMapsOptions& options);

// What one map's colour scale leaves out of one field: values beyond its ends are drawn in the
// end colours.
struct ClippedValues {
  std::string label;                 // the field's ("design", "measured")
  size_t finite = 0;                 // values the field has
  size_t below = 0, above = 0;       // of them, under the scale's low end, over its high end
  double min = 0, max = 0;           // the field's true extremes (+inf, -inf when none)
};

// One map kind's colour scale over every field, and what it clips.
struct CurvatureMapScale {
  std::string file;                  // "mean_sphere", "cylinder", "gauss"
  std::string title, unit;           // "mean sphere", "D"
  reports::ValueRange range;         // the scale (both maps share it)
  std::vector<ClippedValues> clipped;  // per field, in the order of result.fields
};

// The scales WriteCurvatureMaps draws the selected maps on: all fields' values (every value the
// maps draw) with scale_clip_percent clipped at each end (0 by default: the data's own range), at
// least 0.25 D (1 per m^2) wide; cylinder from 0.
std::vector<CurvatureMapScale> CurvatureMapScales(const CurvatureMapsResult& result,
                                                  const CurvatureMapsOptions& options);

struct CurvatureMapsWritten {
  std::vector<std::filesystem::path> files;  // in the order written
  std::vector<CurvatureMapScale> scales;     // of the PNG maps written
};

// Writes the selected maps as PNG (mean_sphere.png, cylinder.png, gauss.png: one panel per field,
// same colour scale and the same area of the plane, the registration and what the scale clips in
// the header) and each field's values as <label>_power.csv into `out_dir` (created); logs what
// each scale clips.
CurvatureMapsWritten WriteCurvatureMaps(const CurvatureMapsResult& result,
                                        const CurvatureMapsOptions& options,
                                        const std::filesystem::path& out_dir);

}  // namespace lensqc::qc
