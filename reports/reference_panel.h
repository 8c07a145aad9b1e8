// Report pieces for the power at the reference points: a table of each point's figures with
// verdicts, reference points and zone circles marked on a map, and a progressive lens's corridor
// profile (mean sphere and cylinder along the meridian through the fitting cross, design against
// measured, the addition marked). Rendered with OpenCV; OpenCV stays out of this header.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/geometry.h"
#include "reports/png.h"  // TextRun
#include "core/verdict.h"

namespace lensqc::reports {

// The text size (scale of reports/draw_text.h) of a page's body text, a text panel's rows: the
// tables drawn as pictures (the reference-point table) use at least this, drawn unscaled.
inline constexpr double kBodyTextScale = 0.48;

// An 8-bit, 3-channel image in memory, rows top to bottom.
struct Image {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;  // width * height * 3, R G B per pixel
  std::vector<TextRun> text{};  // the text drawn on it and where (RenderPage, the reference
                                // table and corridor profile record theirs)
};

// A writable view of someone else's pixels (e.g. a page's map cell): `bgr` for OpenCV's order.
struct ImageView {
  uint8_t* data = nullptr;
  int width = 0, height = 0;
  size_t row_bytes = 0;  // stride
  bool bgr = false;
};
ImageView View(Image& image);

// Writes the image as PNG, atomically. Throws IoError.
void WritePng(const Image& image, const std::filesystem::path& path);

// Design-frame xy (mm) to pixels, the maps' convention: x to the right, y up, `centre_mm` drawn
// at `centre_px`.
struct MapFrame {
  double px_per_mm = 1.0;
  Vec2 centre_mm = Vec2::Zero();
  Vec2 centre_px = Vec2::Zero();
  Vec2 ToPixel(const Vec2& xy_mm) const {
    return Vec2(centre_px.x() + (xy_mm.x() - centre_mm.x()) * px_per_mm,
                centre_px.y() - (xy_mm.y() - centre_mm.y()) * px_per_mm);
  }
};

struct MapMark {
  std::string name;            // "DRP", drawn beside the cross
  Vec2 xy_mm = Vec2::Zero();   // design frame
  double point_radius_mm = 0;  // the fit's circle (solid); 0 draws none
  double zone_radius_mm = 0;   // the zone's circle (dashed); 0 draws none
};

// Draws each mark: a cross at the point, its name, its circles, in black on a white halo so that
// they read on any colour scale. Marks outside the view are clipped.
void MarkReferencePoints(ImageView view, const MapFrame& frame, const std::vector<MapMark>& marks);

// One figure judged against a limit (no verdict: not judged).
struct JudgedFigure {
  double value = std::numeric_limits<double>::quiet_NaN();
  double limit = std::numeric_limits<double>::quiet_NaN();
  double uncertainty = std::numeric_limits<double>::quiet_NaN();
  std::optional<Verdict> verdict;
};

struct ReferenceTableRow {
  std::string name;  // "DRP"
  Vec2 xy_mm = Vec2::Zero();
  double design_mean_sphere_dpt = std::numeric_limits<double>::quiet_NaN();
  double measured_mean_sphere_dpt = std::numeric_limits<double>::quiet_NaN();
  JudgedFigure mean_sphere_error_dpt;
  double design_cylinder_dpt = std::numeric_limits<double>::quiet_NaN();
  double measured_cylinder_dpt = std::numeric_limits<double>::quiet_NaN();
  JudgedFigure cylinder_error_dpt;  // the power-vector difference as a cylinder
  double axis_deg = std::numeric_limits<double>::quiet_NaN();  // measured
  // The measured cylinder is below the axis criterion's lower bound (ANSI Z80.1: no axis
  // tolerance below 0.12 D) or below its noise: the lens has no axis there, and the axis column
  // reads "—" whatever axis_deg holds (a direction of ~0 D of cylinder is noise).
  bool no_axis = false;
  JudgedFigure axis_error_deg;
  size_t count = 0;  // points in the fit's circle
};

struct ReferenceTable {
  std::string title;  // e.g. "Power at the reference points"
  std::vector<ReferenceTableRow> rows;
  // Lens-level figures under the rows: ("Addition error", ...), ("DRP zone max |dS|", ...).
  std::vector<std::pair<std::string, JudgedFigure>> extra;
  std::vector<std::string> notes;  // the standard, the fit radius, the model
};

// The table as an image `width_px` wide (the height follows from the rows). Each judged figure is
// printed as "value / limit" in its verdict's colour (green pass, red fail, amber indeterminate).
// Its text is at least the page's body size (kBodyTextScale); the default width is a page of three
// 520 px cells less a margin, where the report draws it unscaled.
Image RenderReferenceTable(const ReferenceTable& table, int width_px = 1552);

struct CorridorSample {
  double y_mm = 0;
  double design_mean_sphere_dpt = std::numeric_limits<double>::quiet_NaN();
  double measured_mean_sphere_dpt = std::numeric_limits<double>::quiet_NaN();
  double design_cylinder_dpt = std::numeric_limits<double>::quiet_NaN();
  double measured_cylinder_dpt = std::numeric_limits<double>::quiet_NaN();
};

struct CorridorProfile {
  std::string title = "Corridor profile";
  double x_mm = 0;                                             // the meridian x = FC.x
  std::vector<CorridorSample> samples;                         // any order; NaN values leave gaps
  double drp_y_mm = std::numeric_limits<double>::quiet_NaN();  // marked where finite
  double nrp_y_mm = std::numeric_limits<double>::quiet_NaN();
  double fc_y_mm = std::numeric_limits<double>::quiet_NaN();
  double design_addition_dpt = std::numeric_limits<double>::quiet_NaN();
  double measured_addition_dpt = std::numeric_limits<double>::quiet_NaN();
};

// Plot of power against y (horizontal axis y, top of the lens to the right): mean sphere (design
// solid, measured dashed) and cylinder (design solid, measured dashed, its own colour), the
// reference points as vertical lines, the addition as a bracket between DRP and NRP levels.
// Throws InvalidInputError for fewer than 2 samples or a size outside 200..4096 px.
Image RenderCorridorProfile(const CorridorProfile& profile,
                            int width_px = 900,
                            int height_px = 480);

}  // namespace lensqc::reports
