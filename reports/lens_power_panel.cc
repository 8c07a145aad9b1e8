#include "reports/lens_power_panel.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "reports/colormap.h"
#include "reports/draw_text.h"

namespace lensqc::reports {
namespace {

// Drawn straight into the image's R G B bytes: colours are (R, G, B).
const cv::Scalar kInk(30, 30, 30);
const cv::Scalar kNoValue(205, 205, 205);

cv::Scalar Colour(const Rgb& c) { return cv::Scalar(c.r, c.g, c.b); }

// One map in `cell`: the nodes' squares, the marks, the scale bar under it.
void DrawGridMap(cv::Mat& cell, const LensPowerMaps& m, const std::vector<double>& values,
                 double limit, const std::string& title) {
  double reach = std::max(0.05, 1.2 * limit);
  for (double v : values)
    if (std::isfinite(v)) reach = std::max(reach, std::abs(v));
  double extent = 0;
  for (const Vec2& p : m.xy_mm) extent = std::max({extent, std::abs(p.x()), std::abs(p.y())});
  extent += 0.5 * m.step_mm;
  const int top = 30, bar = 46;
  const int side = std::min(cell.cols - 20, cell.rows - top - bar);
  MapFrame frame;
  frame.px_per_mm = side / (2 * extent);
  frame.centre_px = Vec2(cell.cols / 2.0, top + side / 2.0);
  DrawLabel(cell, title, {10, 20}, 0.5, kInk, 1);
  const double half_px = 0.5 * m.step_mm * frame.px_per_mm;
  for (size_t i = 0; i < m.xy_mm.size(); ++i) {
    const Vec2 c = frame.ToPixel(m.xy_mm[i]);
    const cv::Point a(static_cast<int>(std::lround(c.x() - half_px)),
                      static_cast<int>(std::lround(c.y() - half_px)));
    const cv::Point b(static_cast<int>(std::lround(c.x() + half_px)) - 1,
                      static_cast<int>(std::lround(c.y() + half_px)) - 1);
    const double v = values[i];
    const cv::Scalar fill = std::isfinite(v)
                                ? Colour(PaletteColor(Palette::kDiverging, 0.5 + 0.5 * v / reach))
                                : kNoValue;
    cv::rectangle(cell, a, b, fill, cv::FILLED);
  }
  MarkReferencePoints(ImageView{cell.data, cell.cols, cell.rows, cell.step, false}, frame, m.marks);
  // The scale: -reach .. +reach, the limits marked.
  const int y0 = top + side + 10, x0 = 20, w = cell.cols - 40;
  for (int x = 0; x < w; ++x)
    cv::line(cell, {x0 + x, y0}, {x0 + x, y0 + 10},
             Colour(PaletteColor(Palette::kDiverging, x / double(w - 1))), 1);
  if (limit > 0)
    for (double s : {-limit, limit}) {
      const int x = x0 + static_cast<int>(std::lround((0.5 + 0.5 * s / reach) * (w - 1)));
      cv::line(cell, {x, y0 - 3}, {x, y0 + 13}, kInk, 1);
    }
  DrawLabel(cell, Fixed(-reach, 2) + " D", {x0, y0 + 28}, 0.42, kInk, 1);
  const std::string hi = "+" + Fixed(reach, 2) + " D";
  DrawLabel(cell, hi, {x0 + w - LabelWidth(hi, 0.42), y0 + 28}, 0.42, kInk, 1);
  if (limit > 0) {
    const std::string tol = "tolerance +-" + Fixed(limit, 2) + " D";
    DrawLabel(cell, tol, {x0 + w / 2 - LabelWidth(tol, 0.42) / 2, y0 + 28}, 0.42, kInk, 1);
  }
}

}  // namespace

Image RenderLensPowerMaps(const LensPowerMaps& maps, int width_px) {
  if (width_px < 400 || width_px > 4096)
    throw InvalidInputError(Str("lens power maps: width must be 400 to 4096 px, got ", width_px));
  if (!(maps.step_mm > 0) || maps.xy_mm.empty() ||
      maps.sphere_error_dpt.size() != maps.xy_mm.size() ||
      maps.cylinder_error_dpt.size() != maps.xy_mm.size())
    throw InvalidInputError("lens power maps: no nodes, a step that is not > 0 or sizes that differ");
  const int cell_w = width_px / 2;
  const int height = 40 + cell_w - 20 + 30 + 46;
  Image out;
  out.width = width_px;
  out.height = height;
  out.rgb.assign(static_cast<size_t>(width_px) * height * 3, 255);
  cv::Mat img(height, width_px, CV_8UC3, out.rgb.data());
  const TextRecording recording(out.text, img.data, img.cols, img.rows, img.step);
  DrawLabel(img, maps.title, {10, 24}, 0.6, kInk, 1);
  for (int k = 0; k < 2; ++k) {
    cv::Mat cell = img(cv::Rect(k * cell_w, 34, cell_w, height - 34));
    DrawGridMap(cell, maps, k == 0 ? maps.sphere_error_dpt : maps.cylinder_error_dpt,
                k == 0 ? maps.limit_sphere_dpt : maps.limit_cylinder_dpt,
                k == 0 ? "sphere error (D)" : "cylinder error (D)");
  }
  return out;
}

}  // namespace lensqc::reports
