// The check's lens-power stage (issue 29): the LENS's back vertex power at the reference points,
// as a focimeter reads it, from the measured surface (the design's face) and the other surface
// (--front-radius-mm: a spherical front; --other-design / --other-face: any exact surface in the
// design files' one lens coordinate system), the thickness and the index, for the design lens and
// for the made lens; with a prescription (--rx) the criteria of LensPowerCriteria
// (qc/lens/lens_power.h, docs/lens-power.md).
//
// Which surface is which: the design file's face is the measured surface and is the lens's BACK,
// in nurbs' make-sample --side back convention (BackOwnFrame::kMirroredInZ: the lens on its front,
// measured from +z, x and y the lens's, z mirrored), so the design's xy and axes are the lens's
// and its surface power (n - 1) K_own is the back's power matrix F2 as it is. An other surface
// from a design file is in the same coordinates, on the material side (below the back).
//
// The thickness at the PRP: a gauge's (--centre-thickness-mm: the back is moved along z to it),
// else the design files' plus the fixture's thickness error when a fixture is given, else the
// design files'.
//
// The made lens: the made back's power matrix is the design's plus the surface power error that
// the reference-point operator fitted at the point (ReferencePowerStage: at the fixture's pose when
// a fixture is given, else the best fit's), the lens at the made thickness. The back vertex power
// is linear in F2, so the made lens's power is the pencil reading of the lens at the made
// thickness plus that error: exact on axis, first order off it. The made lens's prism is traced
// from both surfaces' normals with the back where the fixture's E puts it (a tilt or a decentring
// made into the lens shows); without a fixture the best fit hides it and the design lens's prism
// is reported, with a note saying so.
#pragma once

#include <filesystem>
#include <limits>
#include <memory>
#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/rigid3.h"
#include "nurbs/design.h"
#include "qc/lens/criteria.h"
#include "qc/lens/lens_power.h"
#include "qc/lens/placement.h"
#include "qc/lens/reference_points.h"
#include "qc/lens/standards.h"

namespace lensqc::reports {
struct Page;
}

namespace lensqc::qc {

// The lens at one reference point: design lens and made lens, minus-cylinder form, TABO axes.
struct LensPointReading {
  std::string name;  // "DRP", "NRP", "PRP"
  Vec2 xy_mm = Vec2::Zero();
  Mat2 design_dpt = Mat2::Zero(), made_dpt = Mat2::Zero();  // back vertex power matrices, D
  SphereCylinder design, made;                              // minus form
  Prism prism;                 // the design lens's prism at the point
  Prism made_prism;            // the made lens's (the design's without a fixture: header)
  double thickness_mm = 0;     // along the chief ray in the glass (made lens)
  bool made_known = false;     // false: the point's power-error fit failed (its note says why)
  // Against the prescription (DRP and PRP: the distance prescription; NRP: distance + addition).
  std::optional<PowerComparison> design_vs_rx, made_vs_rx;
  LensPowerUncertainty u;  // of the made lens's figures (k = 1)
};

// The made lens against the design lens on a square grid over the aperture, as a focimeter reads
// both (minus form, ComparePower of made against design): the making's error in the lens's terms
// (the back's surface power error and the thickness's), NaN where a node has too few measured
// errors near it or a chief ray misses a surface.
struct LensPowerGrid {
  double step_mm = 0;
  std::vector<Vec2> xy_mm;  // node positions (lens = design xy)
  std::vector<double> design_sphere_dpt, design_cylinder_dpt;  // the design lens, minus form
  std::vector<double> sphere_error_dpt, cylinder_error_dpt;    // made - design (ComparePower)
  double max_abs_sphere_error_dpt = std::numeric_limits<double>::quiet_NaN();
  double max_abs_cylinder_error_dpt = std::numeric_limits<double>::quiet_NaN();
  size_t known = 0;  // nodes with a value
  // Against the reference point's tolerances (the lens.DRP.sphere_error_dpt and
  // lens.DRP.cylinder_error_dpt criteria's limits; NaN without a prescription): how many known
  // nodes' |error| exceeds each. A figure, not a verdict: the standards tolerance the lens's power
  // at the reference points, not over the aperture.
  double sphere_limit_dpt = std::numeric_limits<double>::quiet_NaN();
  double cylinder_limit_dpt = std::numeric_limits<double>::quiet_NaN();
  size_t nodes_over_sphere_limit = 0, nodes_over_cylinder_limit = 0;
};

// The back's measured surface power error at its points (the check's power field), for the grid.
struct SurfaceErrorField {
  const std::vector<Vec3>* positions_mm = nullptr;  // design frame
  const std::vector<double>* mean_sphere_dpt = nullptr;
  const std::vector<double>* j0_dpt = nullptr;
  const std::vector<double>* j45_dpt = nullptr;
};

struct LensPowerResult {
  std::vector<LensPointReading> points;  // DRP, NRP, PRP as given
  std::string other_source;   // OtherSurface::source
  double front_radius_mm = std::numeric_limits<double>::quiet_NaN();  // a spherical front's
  double design_thickness_mm = std::numeric_limits<double>::quiet_NaN();  // the files', at the PRP
  double thickness_mm = 0;       // the made lens's, at the PRP
  // "gauge" (--centre-thickness-mm), "design+fixture" or "design"
  std::string thickness_source;
  // The made thickness's standard uncertainty (k = 1) and where it came from: "given"
  // (--centre-thickness-u-mm), "gauge (default)", "fixture" or "thickness tolerance / sqrt 3".
  double thickness_u_mm = 0;
  std::string thickness_u_source;
  double refractive_index = 0;
  double refractive_index_u = 0;  // its standard uncertainty (k = 1)
  std::string convention;        // in words, for result.json
  std::optional<Prescription> rx;              // the prescription (--rx or the job's)
  std::optional<Prescription> rx_compensated;  // --rx-compensated
  // Which one the lens was judged against: "compensated", "prescription" or "" (none).
  std::string judged_against;
  // Mean-sphere difference NRP - DRP of the back vertex powers; NaN without both points.
  double design_addition_dpt = std::numeric_limits<double>::quiet_NaN();
  double made_addition_dpt = std::numeric_limits<double>::quiet_NaN();
  double addition_error_dpt = std::numeric_limits<double>::quiet_NaN();  // made - rx addition
  std::optional<Prism> prp_prism;  // the made lens's at the PRP (the DRP when no PRP was given)
  std::optional<Prism> design_prp_prism;  // the design lens's there
  bool made_pose_known = false;           // under a fixture: the made prism and axis show
  // The design lens against the prescription at the DRP ("design_rx.DRP.*"), and the made lens's
  // criteria (LensPowerCriteria's names prefixed "lens."), both with --rx only.
  std::vector<Criterion> design_criteria, criteria;
  bool design_gives_rx = true;
  std::vector<std::string> notes;
  std::optional<LensPowerGrid> grid;  // with LensPowerInput::surface_errors

  const LensPointReading* Find(const std::string& name) const;
};

// The lens's other surface (its front) in the lens frame, as the check was given it.
struct OtherSurface {
  std::shared_ptr<const ExactSurface> surface;
  SurfaceFrame frame;  // where it lies in the lens frame (SurfaceFrame's x_lens = ...)
  std::string source;  // for messages and result.json: "--front-radius-mm 88.33", the file
  double front_radius_mm = std::numeric_limits<double>::quiet_NaN();  // the sphere's; NaN: a file
  // Written in the design files' one lens coordinate system (--other-design, --other-face): the
  // design's thickness is the two surfaces' distance; false for a spherical front (no thickness).
  bool carries_thickness = false;
};

// --front-radius-mm R: nurbs' exact sphere, apex at the lens origin, R > 0 convex seen from the
// front. Throws InvalidInputError naming the flag for |R| < 25 mm.
OtherSurface SphericalFront(double radius_mm);
// A design file's face as the other surface: written in the design face's coordinates (the lens on
// its front measured from +z, z mirrored: make-sample --side back's frame), so it lies in the lens
// frame mirrored in z as the back does, at the depth the design files put it.
OtherSurface OtherSurfaceFromDesign(std::shared_ptr<const ExactSurface> surface,
                                    std::string source);

// The check's other surface: --front-radius-mm's sphere, else the face --other-face names (the
// selection rule without it) of --other-design, or of the design's own file without it
// (`design`, a file holding both faces). Errors name the flag and the file; the design's own face
// is refused as the other surface.
OtherSurface ReadOtherSurface(double front_radius_mm,
                              const std::filesystem::path& other_design,
                              std::optional<int> other_face,
                              const nurbs::Design& design);

struct LensPowerInput {
  const ExactSurface* back = nullptr;                    // the design's face, the lens's back
  const ReferencePowerResult* reference_power = nullptr;  // the made back's errors at the points
  OtherSurface other;                                     // the front
  // The made lens's centre thickness at the PRP from a gauge (--centre-thickness-mm); unset: the
  // design's (other.carries_thickness) plus the fixture's thickness error when one is given.
  std::optional<double> gauge_thickness_mm;
  // The made thickness's standard uncertainty (k = 1, mm; --centre-thickness-u-mm); NaN: by its
  // source, 0.01 mm for a gauge (kGaugeThicknessUMm), the fixture's thickness error u under a
  // fixture, else thickness_tolerance_mm / sqrt 3 (the made lens anywhere within the tolerance).
  double thickness_u_mm = std::numeric_limits<double>::quiet_NaN();
  double thickness_tolerance_mm = 0.3;  // the placement's |thickness error| limit (--thickness-mm)
  double refractive_index_u = 0;        // the index's standard uncertainty (k = 1)
  // Under a fixture: E (made = E * design, the placement's made_from_design, design frame), its
  // thickness error at the PRP (mm, + more material) and the u of its prism (k = 1, prism
  // dioptres). Unset without a fixture: the best fit hides the made-in prism and axis.
  std::optional<Rigid3d> made_from_design;
  double fixture_thickness_error_mm = 0;  // NaN: undetermined (the design's thickness alone)
  double fixture_prism_u_dpt = 0;
  double fixture_thickness_u_mm = 0;  // the u (k = 1) of that thickness error
  Vec2 prp_mm = Vec2::Zero();  // where the thickness is
  double refractive_index = 1.5;
  std::optional<Prescription> rx;
  // The compensated prescription (as worn, the lab's software's): when given, the design lens and
  // the made lens are judged against it instead of rx (which is recorded).
  std::optional<Prescription> rx_compensated;
  Standard standard = Standard::kAnsiZ80_1_2015;
  LensType lens_type = LensType::kSingleVision;
  // The grid over the aperture (LensPowerGrid): the back's errors at its points (the best fit's
  // power field), nodes every grid_step_mm within aperture_radius_mm, each the mean of the
  // errors within half a step of it (at least 3). Unset: no grid.
  std::optional<SurfaceErrorField> surface_errors;
  double grid_step_mm = 4.0;
  double aperture_radius_mm = 0;
};

// A lens thickness gauge's typical standard uncertainty (k = 1): a reading to 0.01 mm with a
// maximum permissible error of +-0.02 mm gives 0.02 / sqrt 3 = 0.012 mm; 0.01 mm is the default.
inline constexpr double kGaugeThicknessUMm = 0.01;

// The fixture's E, thickness error and prism u from the placement (where the thickness error is
// undetermined, the design's thickness alone).
void AdoptFixture(const Placement& placement, LensPowerInput& in);

// The stage. Throws InvalidInputError with one line naming the option for input that gives no
// lens (a front radius the lens's aperture cannot hold, reference points without a DRP) and
// SolverError where a chief ray misses a surface.
LensPowerResult ComputeLensPower(const LensPowerInput& in);

// The report's lens-power panels (reports/lens_power_panel.h): the design lens against the made
// lens at the reference points with the criteria (a ReferenceTable), and with a grid the maps of
// the made lens's sphere and cylinder error over the aperture; appended to `page`.
void AddLensPowerPanels(const LensPowerResult& r, reports::Page& page);

// result.json's "lens_power" object (docs/lens-power.md); non-finite numbers are null.
nlohmann::json LensPowerJson(const LensPowerResult& r);

}  // namespace lensqc::qc
