// The frame trace of a DCS job (dcs_job.h) as geometry: the outline of the lens as it will be
// edged, in the design frame (mm, xy; the lens seen from the front, +x at 3 o'clock, so the right
// eye's nasal side is at +x and the left eye's at -x: the trace's own orientation, no mirroring
// for either eye), placed at a fitting position and grown by an edge margin (issue 30).
#pragma once

#include <optional>
#include <vector>

#include "core/geometry.h"
#include "qc/lens/dcs_job.h"

namespace lensqc::qc {

// The trace as a polygon about its centre (the polar origin of its radii), counter-clockwise.
std::vector<Vec2> TracePolygon(const DcsTrace& trace);

// The trace's box (its extent along x and y) centre relative to its polar centre: zero for a
// trace centred on its box, as DCS traces usually are.
Vec2 TraceBoxCentre(const DcsTrace& trace);

struct OutlinePlacement {
  Vec2 fitting_mm = Vec2::Zero();     // the fitting position in the design frame
  // The fitting point relative to the trace's box centre (FittingFromBoxCentre); zero: the box
  // centre lies at the fitting position.
  Vec2 fitting_from_box_centre_mm = Vec2::Zero();
  double edge_margin_mm = 1.0;        // growth of the outline (>= 0)
};

// The edged lens's outline, placed.
struct Outline {
  std::vector<Vec2> vertices_mm;   // design frame, counter-clockwise
  Vec2 centre_mm = Vec2::Zero();   // where the trace's polar centre lies
  double edge_margin_mm = 0;       // the growth applied
  double AreaMm2() const;
  bool Contains(const Vec2& p_mm) const;
};

// The trace grown by the margin and placed: the margin is added to every radius (radial growth
// from the trace's centre; for a star-shaped trace the outline stays star-shaped; along an edge
// that is not perpendicular to its radius the growth normal to the edge is margin times the
// cosine of the angle between them, less than a true offset curve's at a rectangle's corners),
// then the trace is moved so that its box centre lies at fitting_mm - fitting_from_box_centre_mm.
Outline PlaceOutline(const DcsTrace& trace, const OutlinePlacement& placement);

// The fitting point relative to the frame's box centre from the job's labels, for `eye` ('R' or
// 'L'): horizontally the decentration (HBOX + DBL) / 2 - monocular PD (IPD) towards the nose
// (+x for the right eye, -x for the left), vertically the fitting height above the box's lower
// edge minus half its height (SEGHT, else OCHT, minus VBOX / 2). nullopt when a label is missing.
// The reading of IPD as monocular and of the heights from the box's lower edge is not verified
// against the standard's text.
std::optional<Vec2> FittingFromBoxCentre(const DcsJob& job);

}  // namespace lensqc::qc
