// The check's lens-power stage (issue 29): the LENS's back vertex power at the reference points,
// as a focimeter reads it, from the measured surface (the design's face) and the other surface
// (--front-radius-mm: a spherical front), the thickness (--centre-thickness-mm) and the index, for
// the design lens and for the made lens; with a prescription (--rx) the criteria of
// LensPowerCriteria (qc/lens/lens_power.h, docs/lens-power.md).
//
// Which surface is which: the design file's face is the measured surface and is the lens's BACK,
// in nurbs' make-sample --side back convention (BackOwnFrame::kMirroredInZ: the lens on its front,
// measured from +z, x and y the lens's, z mirrored), so the design's xy and axes are the lens's
// and its surface power (n - 1) K_own is the back's power matrix F2 as it is.
//
// The made lens: the made back's power matrix is the design's plus the surface power error that
// the reference-point operator fitted at the point (ReferencePowerStage: at the fixture's pose when
// a fixture is given, else the best fit's), the front as given. The back vertex power is linear in
// F2 (Fv = F2 + (I - tau F1)^-1 F1 on axis), so the made lens's power is the design lens's pencil
// reading plus that error: exact on axis, first order off it. The made lens's prism is the design
// lens's: the best fit hides a tilt made into the lens, and under a fixture the tilt is the
// placement's prism figure (not added here).
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "qc/lens/criteria.h"
#include "qc/lens/lens_power.h"
#include "qc/lens/reference_points.h"
#include "qc/lens/standards.h"

namespace lensqc::qc {

// The lens at one reference point: design lens and made lens, minus-cylinder form, TABO axes.
struct LensPointReading {
  std::string name;  // "DRP", "NRP", "PRP"
  Vec2 xy_mm = Vec2::Zero();
  Mat2 design_dpt = Mat2::Zero(), made_dpt = Mat2::Zero();  // back vertex power matrices, D
  SphereCylinder design, made;                              // minus form
  Prism prism;                 // the design lens's prism at the point (the made lens's: header)
  double thickness_mm = 0;     // along the chief ray in the glass (design lens)
  bool made_known = false;     // false: the point's power-error fit failed (its note says why)
  // Against the prescription (DRP and PRP: the distance prescription; NRP: distance + addition).
  std::optional<PowerComparison> design_vs_rx, made_vs_rx;
  LensPowerUncertainty u;  // of the made lens's figures (k = 1)
};

struct LensPowerResult {
  std::vector<LensPointReading> points;  // DRP, NRP, PRP as given
  double front_radius_mm = 0;
  double thickness_mm = 0;
  std::string thickness_source;  // "--centre-thickness-mm"
  double refractive_index = 0;
  std::string convention;        // in words, for result.json
  std::optional<Prescription> rx;
  // Mean-sphere difference NRP - DRP of the back vertex powers; NaN without both points.
  double design_addition_dpt = std::numeric_limits<double>::quiet_NaN();
  double made_addition_dpt = std::numeric_limits<double>::quiet_NaN();
  double addition_error_dpt = std::numeric_limits<double>::quiet_NaN();  // made - rx addition
  std::optional<Prism> prp_prism;  // at the PRP (the DRP when no PRP was given)
  // The design lens against the prescription at the DRP ("design_rx.DRP.*"), and the made lens's
  // criteria (LensPowerCriteria's names prefixed "lens."), both with --rx only.
  std::vector<Criterion> design_criteria, criteria;
  bool design_gives_rx = true;
  std::vector<std::string> notes;

  const LensPointReading* Find(const std::string& name) const;
};

struct LensPowerInput {
  const ExactSurface* back = nullptr;                    // the design's face, the lens's back
  const ReferencePowerResult* reference_power = nullptr;  // the made back's errors at the points
  double front_radius_mm = 0;  // lens convention: > 0 convex seen from the front
  double thickness_mm = 0;     // the made lens's centre thickness at the PRP
  Vec2 prp_mm = Vec2::Zero();  // where the thickness is
  double refractive_index = 1.5;
  std::optional<Prescription> rx;
  Standard standard = Standard::kAnsiZ80_1_2015;
  LensType lens_type = LensType::kSingleVision;
};

// The stage. Throws InvalidInputError with one line naming the option for input that gives no
// lens (a front radius the lens's aperture cannot hold, reference points without a DRP) and
// SolverError where a chief ray misses a surface.
LensPowerResult ComputeLensPower(const LensPowerInput& in);

// result.json's "lens_power" object (docs/lens-power.md); non-finite numbers are null.
nlohmann::json LensPowerJson(const LensPowerResult& r);

}  // namespace lensqc::qc
