// Power where the standards look: at the lens's reference points (ISO 13666: DRP distance, NRP
// near, PRP prism reference point, FC fitting cross), in circles around DRP and NRP (zones), and
// the criteria of a lens standard (qc/lens/standards.h) on them.
//
// The model: the error of the lens's power at a point equals the error of the measured surface's
// power there, the other surface and the thickness as designed, to first order (a thin-lens
// reading: a surface power error adds to the lens's power error). Surface power is (n - 1) times
// the curvature (core/power.h).
//
// The operator: the power error is the curvature of the deviation field. At each reference point,
// in the design's tangent frame there (origin the design surface point above the reference point's
// xy, w along its normal, u along the projection of +x), one least-squares cubic
//   w = a + b u + c v + d u^2 + e u v + f v^2 + (the four cubic terms)
// of the measured points' normal deviations from the exact design (measured point minus its foot
// point), at their foot points' (u, v), over every point whose design-frame xy lies within the
// disc of `point_radius_mm`. Its second-order terms are the error's curvature at the centre; the
// design's own variation over the disc never enters (the deviations are from the exact design),
// the cubic terms take up an error that changes linearly across the disc without biasing the
// centre, and the fit's residuals give each power component's standard uncertainty through the
// coefficients' covariance, which the guard bands need. The disc's radius is the smoothness the
// data are asked to justify: a 4 mm disc holds about 50 points of a 1 mm raster, for a standard
// uncertainty of about 0.01 D in the mean-sphere error at 0.3 um of probe noise (a focimeter's
// 2.5 mm would give 0.05 D). The zones' errors are the same operator on a 1 mm grid.
#pragma once

#include <filesystem>
#include <limits>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/exact_surface.h"
#include "core/geometry.h"
#include "core/power.h"
#include "qc/lens/criteria.h"
#include "qc/lens/standards.h"
#include "reports/reference_panel.h"

namespace lensqc::qc {

// The reference points given for a lens (mm, design frame); any subset.
struct ReferencePoints {
  std::optional<Vec2> drp_mm, nrp_mm, prp_mm, fc_mm;
  // The points present, named "DRP", "NRP", "PRP", "FC", in that order.
  std::vector<std::pair<std::string, Vec2>> Named() const;
  bool Empty() const { return !drp_mm && !nrp_mm && !prp_mm && !fc_mm; }
};

// Reads {"DRP": [x, y], "NRP": [x, y], "PRP": [x, y], "FC": [x, y]} (any subset, mm). Strict:
// an unknown or duplicate key, a value that is not an array of two finite numbers, or anything
// but one object throws InvalidInputError with one line naming the file and the key; a missing
// or unreadable file throws IoError.
ReferencePoints ReadReferencePoints(const std::filesystem::path& path);
// The same from JSON text; `source` names it in messages (a file name or "manifest row 3").
ReferencePoints ParseReferencePoints(const std::string& text, const std::string& source);

// The measured lens as the point fits see it. The vectors are the check's own (nothing copied).
struct PointPowerInput {
  // Probe-compensated points in the design frame (mm), outliers and points off the design left
  // out (the check's good points).
  const std::vector<Vec3>* measured = nullptr;
  const std::vector<Vec3>* design_feet = nullptr;  // their foot points on the design, same order
  const ExactSurface* design = nullptr;            // for the analytic power and the frame
  double refractive_index = kDefaultIndex;
};

struct ReferencePowerOptions {
  // Radius of the disc each reference point's power error is fitted over (mm). A larger disc
  // lowers the noise (as radius^-3 on a raster) and asks the error field to be smooth over it
  // (the cubic terms follow a linear change of its curvature); the design's own variation never
  // enters (the fit is of the deviations).
  double point_radius_mm = 4.0;
  // Radius of the zones around DRP and NRP whose maximum errors are judged (mm).
  double zone_radius_mm = 5.0;
  // Least measured points in a point's disc: 10 cubic coefficients plus 10 degrees of freedom
  // for the residuals that give the uncertainty.
  size_t min_fit_points = 20;
  // Least power sites in a zone for its maximum to stand for the zone: a 1 mm raster puts about
  // 78 in a 5 mm circle, a 0.5 mm site grid about 300; 20 is a 2 mm raster.
  size_t min_zone_sites = 20;
  Standard standard = Standard::kAnsiZ80_1_2015;
  LensType lens_type = LensType::kSingleVision;
  void Validate() const;  // throws InvalidInputError naming the option as the user types it
};

// Power at one reference point. Powers in D; "design" is the exact design's analytic power at the
// point; "measured" is the design's plus the fitted error (measured fit - design fit), so that
// measured - design is the error whatever the fit's smoothing.
struct PointPower {
  std::string name;  // "DRP", ...
  Vec2 xy_mm = Vec2::Zero();
  size_t count = 0;     // measured points in the circle
  bool fitted = false;  // false: too few points, or the points span no quadric (see note)
  std::string note;
  SurfacePower design;    // analytic, at the design point above xy
  SurfacePower measured;  // design + error
  PowerVector design_vector, measured_vector;
  // measured - design as power vectors; its cylinder_error_dpt is the noise-debiased length
  // 2 sqrt(max(0, |dJ|^2 - u_J0^2 - u_J45^2)) (the raw length is cylinder_error_raw_dpt).
  PowerError error;
  double cylinder_error_raw_dpt = std::numeric_limits<double>::quiet_NaN();
  double axis_error_deg = std::numeric_limits<double>::quiet_NaN();  // measured - design axis,
                                                                     // (-90, 90]
  // Standard uncertainties (k = 1) of the error from the fit's residuals (the probe noise and
  // whatever error the cubic cannot follow).
  double u_mean_sphere_dpt = std::numeric_limits<double>::quiet_NaN();
  double u_j0_dpt = std::numeric_limits<double>::quiet_NaN();
  double u_j45_dpt = std::numeric_limits<double>::quiet_NaN();
  double u_cylinder_error_dpt = std::numeric_limits<double>::quiet_NaN();  // 2 u_J
  double u_axis_error_deg = std::numeric_limits<double>::quiet_NaN();  // u_J / C_design, degrees
  double residual_rms_um = std::numeric_limits<double>::quiet_NaN();
};

// The fit at one point (see the file comment). Never throws for too few points: `fitted` false
// with a note. Throws InvalidInputError for inconsistent input (null pointers, sizes differ).
PointPower PowerAtPoint(const std::string& name,
                        const Vec2& xy_mm,
                        const PointPowerInput& input,
                        const ReferencePowerOptions& options);

// Per-site power errors over the zones (the check: PowerAtPoint on a 1 mm grid), as power vectors.
struct SiteErrors {
  std::vector<Vec2> xy_mm;                    // site positions, design frame
  std::vector<double> mean_sphere_error_dpt;  // dM per site
  std::vector<double> j0_error_dpt;           // dJ0 per site
  std::vector<double> j45_error_dpt;          // dJ45 per site
  // The cylinder error per site when the sites' fits give it (noise-debiased); empty: from
  // 2 |(dJ0, dJ45)|.
  std::vector<double> cylinder_error_dpt;
  // Expanded uncertainties (k = 2) of one site's |dM| and 2 |dJ|: the guard bands of the zone
  // criteria. NaN (the default): twice the zone's own reference-point fit's u, the same operator
  // size and point density and so the same noise per site. (The local noise of overlapping site
  // fits against their neighbours would understate it: neighbouring fits share most points.)
  double mean_sphere_uncertainty_dpt = std::numeric_limits<double>::quiet_NaN();
  double cylinder_uncertainty_dpt = std::numeric_limits<double>::quiet_NaN();
};

// The largest errors within a zone. A NaN site is skipped.
struct ZoneErrors {
  std::string name;  // "DRP", "NRP"
  Vec2 centre_mm = Vec2::Zero();
  double radius_mm = 0;
  size_t count = 0;  // sites in the circle
  double max_abs_mean_sphere_error_dpt = std::numeric_limits<double>::quiet_NaN();
  Vec2 max_mean_sphere_at_mm = Vec2::Zero();
  double max_cylinder_error_dpt = std::numeric_limits<double>::quiet_NaN();  // 2 |dJ|
  Vec2 max_cylinder_at_mm = Vec2::Zero();
};
ZoneErrors EvaluateZone(const std::string& name,
                        const Vec2& centre_mm,
                        double radius_mm,
                        const SiteErrors& sites);

struct ReferencePowerResult {
  std::vector<PointPower> points;  // in ReferencePoints::Named() order
  double addition_error_dpt = std::numeric_limits<double>::quiet_NaN();  // dM(NRP) - dM(DRP)
  double u_addition_error_dpt = std::numeric_limits<double>::quiet_NaN();
  double design_addition_dpt = std::numeric_limits<double>::quiet_NaN();  // M(NRP) - M(DRP)
  std::vector<ZoneErrors> zones;                                          // DRP, NRP where given
  std::vector<Criterion> criteria;
  ReferencePowerOptions options;
  // Where the points were evaluated: "best fit" (the made surface in its best-fit pose) or
  // "fixture" (the made surface where the fixture puts it).
  std::string frame = "best fit";
  std::vector<std::string> notes;  // what was not judged and why (a progressive without an NRP)
};

// Every reference point's power, the addition, the zones (from `sites`; none when it is empty)
// and the criteria of options.standard for options.lens_type:
// - single vision: at every given point but FC, "<P>.mean_sphere_error_dpt",
//   "<P>.cylinder_error_dpt", "<P>.axis_error_deg" (none where the design cylinder is below the
//   axis table's first bound);
// - progressive: those at the DRP only, and "addition_error_dpt" when DRP and NRP are given;
// - zones (where sites are given): "<P>.zone_mean_sphere_error_dpt" and
//   "<P>.zone_cylinder_error_dpt" for DRP and (progressive) NRP, limited like the point's
//   mean-sphere error (at the NRP: the addition's tolerance) and cylinder error.
// Tolerances come from the tables by the design's power at the point: the sphere row by the larger
// |principal meridian power| of the design surface (a surface-only model: the surface's design
// power stands for the lens's), the cylinder by the design cylinder, the axis by the design
// cylinder, the addition by the design addition. Guard bands U = 2 u.
// Throws InvalidInputError for invalid options or inconsistent input.
ReferencePowerResult EvaluateReferencePoints(const ReferencePoints& points,
                                             const PointPowerInput& input,
                                             const SiteErrors& sites,
                                             const ReferencePowerOptions& options);

// result.json's "reference_points" object: one object per point (x_mm, y_mm,
// design_mean_sphere_dpt, measured_mean_sphere_dpt, mean_sphere_error_dpt, design_cylinder_dpt,
// measured_cylinder_dpt, cylinder_error_dpt, axis_deg, design_axis_deg, axis_error_deg,
// j0_error_dpt, j45_error_dpt, count and the uncertainties u_*), "addition_error_dpt", "zones",
// "standard", "lens_type", the radii. Non-finite numbers are null.
nlohmann::json ReferencePointsJson(const ReferencePowerResult& result);

// Report pieces from a result (reports/reference_panel.h draws them):
// the table of each point's figures with the verdicts of its criteria, the addition and zones;
reports::ReferenceTable ReferenceTableOf(const ReferencePowerResult& result);
// a mark per reference point with the fit's circle, and the zone circle for DRP and NRP where
// the result has zones;
std::vector<reports::MapMark> ReferenceMapMarks(const ReferencePowerResult& result);
// the corridor profile of a progressive lens: the point fit (same operator and radius) every
// `step_mm` along the meridian x = FC.x (or DRP.x without an FC) from y_from_mm to y_to_mm,
// design (analytic) and measured (design + fitted error) mean sphere and cylinder; DRP, NRP and FC
// marked, the design addition and the measured one (design + addition error). A sample whose
// fit fails has NaN measured values. Throws InvalidInputError without FC and DRP or for a step
// that is not positive.
reports::CorridorProfile CorridorProfileOf(const ReferencePowerResult& result,
                                           const PointPowerInput& input,
                                           double y_from_mm,
                                           double y_to_mm,
                                           double step_mm = 0.5);

}  // namespace lensqc::qc
