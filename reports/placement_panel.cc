#include "reports/placement_panel.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "reports/draw_text.h"
#include "reports/png.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"

namespace lensqc::reports {
namespace {

const cv::Scalar kInk(30, 30, 30);
const cv::Scalar kGrey(150, 150, 150);
const cv::Scalar kLight(225, 225, 225);
const cv::Scalar kBlue(170, 90, 20);  // BGR

cv::Scalar Bgr(const Rgb& c) { return cv::Scalar(c.b, c.g, c.r); }

void Text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.45,
          const cv::Scalar& color = kInk, int thickness = 1) {
  DrawLabel(img, s, at, scale, color, thickness);
}

// Pixel of a design-frame point (x right, y up) in a view centred at `c` with `scale` px per mm.
cv::Point2d ToPx(const Vec2& p, const cv::Point2d& c, double scale) {
  return {c.x + p.x() * scale, c.y - p.y() * scale};
}

void DashedLine(cv::Mat& img, cv::Point2d a, cv::Point2d b, const cv::Scalar& color) {
  const double len = std::hypot(b.x - a.x, b.y - a.y);
  const int dashes = std::max(1, int(len / 8));
  for (int k = 0; k < dashes; k += 2) {
    const double t0 = double(k) / dashes, t1 = double(k + 1) / dashes;
    cv::line(img, a + (b - a) * t0, a + (b - a) * t1, color, 1, cv::LINE_AA);
  }
}

// The lens seen from +z: outline, design axis (dashed), made axis, prism base arrow at the PRP.
void DrawTopView(cv::Mat& img, cv::Rect box, const PlacementPanelData& d) {
  const int top = d.draw_axis ? 34 : 20;  // the caption's lines
  const cv::Point2d c(box.x + box.width / 2.0, box.y + top + (box.height - top) / 2.0);
  const double radius_px = std::min(box.width, box.height - top) / 2.0 - 6;
  const double scale = radius_px / std::max(d.face_radius_mm, 1e-6);
  Text(img, "seen from +z", {box.x + 4, box.y + 14}, 0.4, kGrey);
  if (d.draw_axis)
    Text(img, "axis: design dashed, made solid", {box.x + 4, box.y + 30}, 0.38, kBlue);
  cv::circle(img, c, int(radius_px), kInk, 1, cv::LINE_AA);
  cv::line(img, c - cv::Point2d(radius_px, 0), c + cv::Point2d(radius_px, 0), kLight, 1);
  cv::line(img, c - cv::Point2d(0, radius_px), c + cv::Point2d(0, radius_px), kLight, 1);
  Text(img, "+x", c + cv::Point2d(radius_px - 18, -4), 0.38, kGrey);
  Text(img, "+y", c + cv::Point2d(4, -radius_px + 12), 0.38, kGrey);
  if (d.draw_axis) {
    auto axis_line = [&](double deg, bool dashed, const cv::Scalar& colour) {
      const double a = deg * M_PI / 180.0;
      const cv::Point2d u(std::cos(a) * radius_px, -std::sin(a) * radius_px);
      if (dashed) DashedLine(img, c - u, c + u, colour);
      else cv::line(img, c - u, c + u, colour, 2, cv::LINE_AA);
    };
    axis_line(d.design_axis_deg, true, kInk);
    axis_line(d.design_axis_deg + d.axis_error_deg, false, kBlue);
  }
  if (d.draw_prism) {
    // Arrow length: the face radius at 1 prism dioptre, at least 12 px so a small prism shows.
    const double a = d.prism_base_deg * M_PI / 180.0;
    const cv::Point2d from = ToPx(d.prp_mm, c, scale);
    const double len = std::max(12.0, std::min(1.0, d.prism_dpt) * radius_px);
    const cv::Point2d to = from + cv::Point2d(std::cos(a) * len, -std::sin(a) * len);
    cv::arrowedLine(img, from, to, cv::Scalar(40, 40, 190), 2, cv::LINE_AA, 0, 0.2);
    Text(img, "base " + Fixed(d.prism_base_deg, 0), to + cv::Point2d(4, -4), 0.4,
         cv::Scalar(40, 40, 190));
  }
  cv::drawMarker(img, ToPx(d.prp_mm, c, scale), kInk, cv::MARKER_CROSS, 10, 1);
}

// The decentration of the design origin in a target whose ring is the limit.
void DrawDecentration(cv::Mat& img, cv::Rect box, const PlacementPanelData& d) {
  const cv::Point2d c(box.x + box.width / 2.0, box.y + box.height / 2.0 + 8);
  const double ring_px = std::min(box.width, box.height - 24) / 2.0 - 10;
  Text(img, "decentration", {box.x + 4, box.y + 14}, 0.4, kGrey);
  const double limit = d.decentration_limit_mm > 0
                           ? d.decentration_limit_mm
                           : std::max(0.1, 1.25 * d.decentration_mm.norm());
  const double scale = 0.8 * ring_px / limit;
  cv::circle(img, c, int(limit * scale), kGrey, 1, cv::LINE_AA);
  cv::line(img, c - cv::Point2d(ring_px, 0), c + cv::Point2d(ring_px, 0), kLight, 1);
  cv::line(img, c - cv::Point2d(0, ring_px), c + cv::Point2d(0, ring_px), kLight, 1);
  Text(img, (d.decentration_limit_mm > 0 ? "limit " : "") + Fixed(limit, 2) + " mm",
       c + cv::Point2d(4, -limit * scale - 4), 0.38, kGrey);
  if (!d.draw_decentration) {
    Text(img, d.decentration_missing, c + cv::Point2d(-45, ring_px * 0.5), 0.45, kGrey);
    return;
  }
  Vec2 v = d.decentration_mm;
  const double shown = std::min(v.norm(), 1.1 * limit);  // a far point sits on the edge
  if (v.norm() > 0) v *= shown / v.norm();
  const cv::Point2d p = ToPx(v, c, scale);
  cv::line(img, c, p, kBlue, 1, cv::LINE_AA);
  cv::circle(img, p, 4, kBlue, cv::FILLED, cv::LINE_AA);
}

// The notes broken into lines no wider than `width_px` at `scale` (words longer than a line stay
// whole).
std::vector<std::string> WrapText(const std::vector<std::string>& paragraphs, double scale,
                                  int width_px) {
  std::vector<std::string> lines;
  for (const std::string& p : paragraphs) {
    std::istringstream words(p);
    std::string word, line;
    while (words >> word) {
      const std::string longer = line.empty() ? word : line + " " + word;
      if (!line.empty() && LabelWidth(longer, scale) > width_px) {
        lines.push_back(line);
        line = word;
      } else {
        line = longer;
      }
    }
    if (!line.empty()) lines.push_back(line);
  }
  return lines;
}

}  // namespace

void DrawPlacementPanel(cv::Mat& page, const PixelRegion& where, const PlacementPanelData& d) {
  if (page.type() != CV_8UC3)
    throw InvalidInputError("placement panel: the page must be an 8-bit BGR image");
  const cv::Rect region(where.x, where.y, where.width, where.height);
  if (region.width < 200 || region.height < 200 ||
      (region & cv::Rect(0, 0, page.cols, page.rows)) != region)
    throw InvalidInputError(Str("placement panel: region ", region.width, "x", region.height,
                                " at (", region.x, ", ", region.y,
                                ") is not inside the page or below 200x200 px"));
  cv::Mat img = page(region);
  img.setTo(cv::Scalar(255, 255, 255));
  Text(img, d.title, {10, 24}, 0.6, kInk, 1);
  const int row_h = 20;
  const auto notes = WrapText(d.notes, 0.38, region.width - 2 * int(0.03 * region.width));
  const int table_h = row_h * int(d.rows.size()) + (row_h - 4) * int(notes.size()) + 16;
  const int view_h = std::max(120, region.height - 34 - table_h);
  const int half = region.width / 2;
  DrawTopView(img, cv::Rect(0, 34, half, view_h), d);
  DrawDecentration(img, cv::Rect(half, 34, region.width - half, view_h), d);
  // The table: label, value, limit, verdict in columns scaled to the width.
  int y = 34 + view_h + 18;
  const int x_label = int(0.03 * region.width), x_value = int(0.28 * region.width);
  const int x_limit = int(0.66 * region.width), x_verdict = int(0.81 * region.width);
  for (const PlacementPanelRow& r : d.rows) {
    Text(img, r.label, {x_label, y}, 0.45);
    Text(img, r.value, {x_value, y}, 0.42);
    if (!r.limit.empty()) Text(img, r.limit, {x_limit, y}, 0.42, kGrey);
    if (r.verdict)
      Text(img, r.evaluated ? ToString(*r.verdict) : "not judged", {x_verdict, y}, 0.5,
           Bgr(VerdictRgb(*r.verdict)), 1);
    y += row_h;
  }
  for (const std::string& line : notes) {
    Text(img, line, {x_label, y}, 0.38, kGrey);
    y += row_h - 4;
  }
}

void WritePlacementPanelPng(const PlacementPanelData& data, int width_px, int height_px,
                            const std::filesystem::path& png_path) {
  if (width_px < 200 || height_px < 200 || width_px > 8192 || height_px > 8192)
    throw InvalidInputError(
        Str("placement panel size must be 200 to 8192 px, got ", width_px, "x", height_px));
  cv::Mat img(height_px, width_px, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawPlacementPanel(img, PixelRegion{0, 0, width_px, height_px}, data);
  WritePngFile(PixelRows{img.data, img.cols, img.rows, img.step, ChannelOrder::kBgr}, png_path);
}

}  // namespace lensqc::reports
