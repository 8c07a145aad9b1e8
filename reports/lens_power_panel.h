// The report's lens-power maps (issue 29): the made lens's sphere and cylinder error against the
// design lens, as a focimeter reads both, on the grid the check's lens-power stage computed over
// the aperture; drawn as squares of a diverging colour scale, side by side, with their scales and
// the reference points marked. The table of the reference points beside it is a ReferenceTable
// (reports/reference_panel.h). Rendered with OpenCV; OpenCV stays out of this header.
#pragma once

#include <string>
#include <vector>

#include "core/geometry.h"
#include "reports/reference_panel.h"  // Image, MapMark

namespace lensqc::reports {

struct LensPowerMaps {
  std::string title = "made lens - design lens";
  double step_mm = 0;                           // the grid's node spacing (> 0)
  std::vector<Vec2> xy_mm;                      // node positions, lens (= design) xy
  std::vector<double> sphere_error_dpt;         // per node, NaN: no value (drawn grey)
  std::vector<double> cylinder_error_dpt;       // per node, NaN: no value
  double limit_sphere_dpt = 0, limit_cylinder_dpt = 0;  // marked on the scales where > 0
  std::vector<MapMark> marks;                   // the reference points
};

// The two maps side by side, `width_px` wide. Each map's scale is symmetric about zero and
// reaches at least 0.05 D and 1.2 times its limit. Throws InvalidInputError for inconsistent
// sizes, a step that is not > 0, no node, or a width outside 400..4096 px.
Image RenderLensPowerMaps(const LensPowerMaps& maps, int width_px = 1040);

}  // namespace lensqc::reports
