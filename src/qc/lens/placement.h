// Placement of a lens against its fixture: how the made surface sits relative to where the design
// should be, in lens terms (axis, decentration, thickness, prism), each with its standard
// uncertainty and judged against ANSI Z80.1-2015 style limits. And the probe-radius diagnostic: the
// ball radius the measured centres fit best.
//
// Frames (docs/placement.md):
// - The fixture file gives design_from_machine: where the design should sit in the machine frame.
//   The measurement frame is the machine frame.
// - The check's best fit gives design_from_measurement (design ~ design_from_measurement * points).
// - E = design_from_machine * design_from_measurement^-1 carries the design onto the made surface
//   in the design frame: made = E * design. A perfect lens on a perfect fixture has E = identity.
#pragma once

#include <filesystem>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/rigid3.h"
#include "qc/lens/criteria.h"
#include "registration/exact_refinement.h"
#include "reports/placement_panel.h"

namespace lensqc::qc {

using registration::Mat6;
using registration::Vec6;

// Reads {"design_from_machine": [[4x4 row-major, mm]]}. Strict: exactly that one key (duplicates
// and unknown keys refused), four rows of four finite numbers, an orthonormal rotation within 1e-6,
// last row 0 0 0 1. Throws IoError (missing, unreadable) or InvalidInputError, one line naming the
// file and the field.
Rigid3d ReadFixtureFile(const std::filesystem::path& path);

// ANSI Z80.1-2015 axis tolerance by cylinder power: cylinders up to and including
// max_cylinder_dpt (and above the previous row's) get +-limit_deg. Below the first row's
// min_cylinder_dpt there is no axis tolerance.
struct AxisToleranceRow {
  double max_cylinder_dpt;  // upper end of the row's cylinder range (inclusive); inf for the last
  double limit_deg;         // +- axis tolerance, degrees
};
struct AxisToleranceTable {
  double min_cylinder_dpt;  // below this cylinder no axis tolerance applies
  std::vector<AxisToleranceRow> rows;
};
const AxisToleranceTable& AnsiZ80AxisTable();
// The limit for `cylinder_dpt` (>= 0); NaN below the table's minimum (no axis criterion).
double AxisToleranceDeg(const AxisToleranceTable& table, double cylinder_dpt);

// How placement is computed and judged. A limit of NaN turns its criterion off.
struct PlacementOptions {
  Vec2 prp_mm = Vec2::Zero();     // prism reference point (x, y), design frame, mm (--prp)
  double refractive_index = 1.5;  // n of the lens material: prism = 100 (n - 1) tan(theta)
  // Axis limit, degrees: unset = from the ANSI Z80.1-2015 table by the design's cylinder at the
  // PRP (none below 0.12 D); NaN = off; a number = that limit whatever the cylinder.
  std::optional<double> axis_limit_deg;
  double prism_limit_dpt = 0.33;       // prism at the PRP, prism dioptres
  double decentration_limit_mm = 1.0;  // |decentration| of the design origin, mm
  double thickness_limit_mm = 0.3;     // |thickness error| at the PRP, mm
  double coverage_factor = 2.0;        // guard band U = k * standard uncertainty
  double symmetry_radius_mm = 25.0;    // the design's symmetries are tested within this radius

  // Throws InvalidInputError naming the option (--prp, --index, axis_deg, ...).
  void Validate() const;
};

// One figure of the placement: its value, standard uncertainty (k = 1) and whether the data
// determine it. An undetermined figure keeps the value the fit started from and has u = NaN.
// A figure that changes along a symmetry of the design (a motion that carries the design onto
// itself: qc/lens/design_symmetry.h) is not applicable to the design -- a sphere's axis and
// decentration, an asphere's axis, a torus's decentration along its weaker meridian -- and is
// also undetermined; one that changes along a direction only these data leave free is
// applicable but undetermined, which keeps the lens from a verdict.
struct PlacementFigure {
  double value = 0.0;
  double u = 0.0;
  bool determined = true;
  bool applicable = true;
};

struct Placement {
  Rigid3d design_from_machine;      // the fixture
  Rigid3d design_from_measurement;  // the fit
  Rigid3d made_from_design;         // E = design_from_machine * design_from_measurement^-1
  Vec2 prp_mm = Vec2::Zero();
  double refractive_index = 1.5;
  double design_cylinder_dpt = 0.0;  // the design's surface cylinder at the PRP, (n - 1)|k1 - k2|
  double design_axis_deg = 0.0;  // its plus-cylinder axis (weaker meridian), TABO from +z, [0, 180)
  double face_radius_mm = 0.0;   // largest |x, y| of the design's bounds (for the drawing)

  // The design is its own image under a half turn about z (a toric): the axis error is then
  // given as a cylinder axis is, in (-90, 90].
  bool half_turn_symmetric = false;
  // Twist of E about the design's z (swing-twist), counter-clockwise seen from +z, (-180, 180]
  // ((-90, 90] when half_turn_symmetric).
  PlacementFigure axis_error_deg;
  PlacementFigure decentration_x_mm, decentration_y_mm;  // E * (0, 0, 0), x and y, design frame
  // |(x, y)|; for a design that slides along itself in one direction (a torus along its weaker
  // meridian) the decentration across that direction (decentration_across_symmetry).
  PlacementFigure decentration_mm;
  bool decentration_across_symmetry = false;
  // z of the made surface minus z of the design at the PRP (x, y): + is more material.
  PlacementFigure thickness_error_mm;
  PlacementFigure prism_dpt;       // 100 (n - 1) tan(theta), theta between the normals at the PRP
  PlacementFigure prism_base_deg;  // towards the thicker edge, TABO angle seen from +z, [0, 360)
  PlacementFigure tilt_arcmin;     // theta

  // axis_deg, prism_dpt, decentration_mm, thickness_mm: each where its limit is set and the
  // figure applies to the design (not applicable: a note, no criterion).
  std::vector<Criterion> criteria;
  std::vector<std::string> notes;   // e.g. why there is no axis criterion
};

// The fit the placement is computed from (a registration's final exact refinement).
struct PlacementFit {
  Rigid3d design_from_measurement;
  Mat6 covariance = Mat6::Zero();  // ExactRefinementResult::covariance (rad, mm; design frame)
  std::vector<registration::UndeterminedDirection> undetermined;
  double characteristic_length_mm = 1.0;  // L of the undetermined directions' scaled form
};
PlacementFit FitOf(const registration::ExactRefinementResult& refinement);

// Computes E and its lens terms at options.prp_mm, and judges them. The design's symmetries are
// found from the design over options.symmetry_radius_mm (qc/lens/design_symmetry.h). Throws
// InvalidInputError for invalid options or a PRP with no design surface point (the message names
// --prp-mm), or a fixture that puts the design beside the measured lens (naming --fixture).
Placement ComputePlacement(const ExactSurface& design, const PlacementFit& fit,
                           const Rigid3d& design_from_machine, const PlacementOptions& options);

// result.json's `placement` object: every figure with `_u` (null when undetermined) and
// `_determined`, E and the fixture as 4x4 matrices, the criteria and the notes.
nlohmann::json PlacementJson(const Placement& placement);

// The report panel's content (figures as text, verdicts and the drawing's vectors).
reports::PlacementPanelData PanelDataOf(const Placement& placement);

// The probe-radius diagnostic: a constant offset rho of the ball centres along the design normal,
// fitted jointly with the six pose DOFs (least squares of the centres' signed distances minus rho,
// Gauss-Newton from the given pose). rho is the probe radius the data fit best.
struct ProbeRadiusOptions {
  double warn_sigmas = 3.0;  // warn when |rho - given| > warn_sigmas * u ...
  double warn_min_mm = 0.020;  // ... and > this
  double warn_min_explained = 0.75;  // ... and the offset explains this much of the residual
                                     // above the noise (a form error explains less)
  int max_iterations = 30;
  // At most this many centres are fitted: a larger set (a scanner's million) is thinned to every
  // k-th centre first, which leaves rho's uncertainty far below warn_min_mm (0: fit every centre).
  size_t max_points = 50000;
  void Validate() const;  // throws InvalidInputError naming the field
};
struct ProbeRadiusDiagnostic {
  double radius_mm = 0.0;  // rho
  double u_mm = 0.0;       // its standard uncertainty (k = 1)
  double given_radius_mm = 0.0;
  int points_used = 0;
  bool converged = false;
  // What the offset explains (issue 33.1): the RMS of the centres' distances to the design at the
  // check's pose with the given radius, and after the joint fit of the pose and rho; the local
  // noise of the latter. A form error (astigmatism, a wave) also pulls rho, but leaves most of
  // its residual behind: the warning needs the offset to explain most of what lies above the
  // noise.
  double rms_given_um = 0.0, rms_fitted_um = 0.0, noise_um = 0.0;
  double explained_fraction = 0.0;  // 1 - (rms_fitted^2 - noise^2) / (rms_given^2 - noise^2)
  std::string warning;  // empty unless rho differs from the given radius (see the options)
  std::string note;     // why no radius was fitted (converged = false); empty otherwise
};
// `ball_centres_in_measurement`: the recorded (uncompensated) centres; `design_from_measurement`:
// the check's final pose. Throws InvalidInputError for no or non-finite points.
ProbeRadiusDiagnostic DiagnoseProbeRadius(const ExactSurface& design,
                                          const std::vector<Vec3>& ball_centres_in_measurement,
                                          const Rigid3d& design_from_measurement,
                                          double given_radius_mm,
                                          const ProbeRadiusOptions& options = {});
nlohmann::json ProbeRadiusJson(const ProbeRadiusDiagnostic& d);

}  // namespace lensqc::qc
