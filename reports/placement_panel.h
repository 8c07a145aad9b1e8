// The placement panel of a report: the lens seen from +z (design x to the right, y up) with the
// design's and the made lens's axis, the decentration of the design origin and the prism base
// arrow, above a table of the placement figures with their verdicts. Drawn into a region of a page
// the caller gives; the content comes as plain text and numbers (reports knows nothing of qc).
// OpenCV stays out of this header: the page is passed as a cv::Mat declared, not defined, here.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "reports/colormap.h"

namespace cv {
class Mat;
}  // namespace cv

namespace lensqc::reports {

// A rectangle of the page in pixels (x to the right, y down from the top-left corner).
struct PixelRegion {
  int x = 0, y = 0, width = 0, height = 0;
};

// One line of the table: "axis error   +4.02 ± 0.01°   limit 3°   fail".
struct PlacementPanelRow {
  std::string label;    // "axis error"
  std::string value;    // "+4.02 ± 0.01°", or "undetermined"
  std::string limit;    // "3°", "" when the figure is not judged
  std::optional<Verdict> verdict;  // none when the figure is not judged; drawn in its colour
  bool evaluated = true;  // false: its criterion could not be evaluated (drawn "not judged")
};

struct PlacementPanelData {
  std::string title = "Placement against the fixture";
  std::vector<PlacementPanelRow> rows;
  std::vector<std::string> notes;  // drawn under the table, one line each (e.g. no axis criterion)
  // The drawing (design frame, seen from +z).
  double face_radius_mm = 30.0;    // the circle drawn for the lens
  bool draw_axis = false;          // a cylinder axis exists and is determined
  double design_axis_deg = 0.0;    // the design's cylinder axis at the PRP, TABO
  double axis_error_deg = 0.0;     // the made axis is design_axis_deg + axis_error_deg
  bool draw_decentration = false;  // determined in both x and y
  // Why it is not drawn: "undetermined", or "not applicable" (a symmetry of the design).
  std::string decentration_missing = "undetermined";
  Vec2 decentration_mm = Vec2::Zero();
  double decentration_limit_mm = 0.0;  // a circle of this radius about the design origin; 0: none
  bool draw_prism = false;
  double prism_dpt = 0.0;
  double prism_base_deg = 0.0;  // TABO, seen from +z
  Vec2 prp_mm = Vec2::Zero();
};

// Draws into `region` of `page` (an 8-bit, 3-channel BGR image, as the report pages are). Throws
// InvalidInputError when the page is not such an image, or the region is not inside the page or
// is smaller than 200 x 200 pixels.
void DrawPlacementPanel(cv::Mat& page, const PixelRegion& region, const PlacementPanelData& data);

// The panel alone as a PNG of width x height pixels (for tests and stand-alone use). Throws as
// above and IoError when the file cannot be written.
void WritePlacementPanelPng(const PlacementPanelData& data, int width_px, int height_px,
                            const std::filesystem::path& png_path);

}  // namespace lensqc::reports
