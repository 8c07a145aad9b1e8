#include "reports/page.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "reports/draw_text.h"
#include "reports/png.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/statistics.h"
#include "core/parallel.h"

namespace lensqc::reports {
namespace {

const cv::Scalar kInk(30, 30, 30);
const cv::Scalar kGrey(150, 150, 150);
const cv::Scalar kWhite(255, 255, 255);

cv::Scalar Bgr(const Rgb& c) { return cv::Scalar(c.b, c.g, c.r); }

void Text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.5,
          const cv::Scalar& color = kInk, int thickness = 1) {
  DrawLabel(img, s, at, scale, color, thickness);
}

int TextWidth(const std::string& s, double scale = 0.5, int thickness = 1) {
  return LabelWidth(s, scale, thickness);
}

std::string Format(double v, double step) {
  std::ostringstream out;
  int decimals = 0;
  if (step > 0 && step < 1) decimals = std::min(6, static_cast<int>(std::ceil(-std::log10(step) - 1e-9)));
  if (step > 0 && std::abs(step * std::pow(10.0, decimals) - std::round(step * std::pow(10.0, decimals))) > 1e-6)
    ++decimals;
  out << std::fixed << std::setprecision(decimals) << v;
  return out.str();
}

double Normalised(double v, const ValueRange& r) {
  return r.max > r.min ? (v - r.min) / (r.max - r.min) : 0.5;
}

// A title along the top of a cell, shrunk to fit the cell's width (wrapped where even that is
// too wide; the second line overlaps nothing as the drawing starts 40 px down).
void Title(cv::Mat& cell, const std::string& title) {
  const int width = cell.cols - 20;
  const double scale = FitLabelScale(title, width, 0.6, 0.45);
  const std::vector<std::string> lines = WrapLabel(title, width, scale);
  for (size_t i = 0; i < lines.size() && i < 2; ++i)
    Text(cell, lines[i], {10, (lines.size() > 1 ? 16 : 24) + 16 * static_cast<int>(i)}, scale);
}

// An up (or down) pointing triangle of the colour `fill`, outlined, its base on y = base.
void EndTriangle(cv::Mat& img, int x0, int x1, int base, int tip, const cv::Scalar& fill) {
  const std::vector<cv::Point> corners = {{x0, base}, {x1, base}, {(x0 + x1) / 2, tip}};
  cv::fillConvexPoly(img, corners, fill, cv::LINE_AA);
  cv::polylines(img, corners, true, kInk, 1, cv::LINE_AA);
}

// Vertical colour bar with ticks and marks in `bar`; a triangle over an end beyond which
// `clipping` counts values. A mark stands out past both sides of the bar with a pointer on its
// left, so a limit at the bar's end is seen as well as one inside it.
void DrawColourBar(cv::Mat& img,
                   cv::Rect bar,
                   const ValueRange& range,
                   Palette palette,
                   const std::string& unit,
                   const std::vector<double>& marks,
                   const RangeClipping& clipping) {
  for (int y = 0; y < bar.height; ++y) {
    const double t = 1.0 - (y + 0.5) / bar.height;
    cv::line(img, {bar.x, bar.y + y}, {bar.x + bar.width - 1, bar.y + y},
             Bgr(PaletteColor(palette, t)));
  }
  cv::rectangle(img, bar, kInk, 1);
  if (clipping.above > 0)
    EndTriangle(img, bar.x, bar.x + bar.width - 1, bar.y - 2, bar.y - 12,
                Bgr(PaletteColor(palette, 1.0)));
  if (clipping.below > 0)
    EndTriangle(img, bar.x, bar.x + bar.width - 1, bar.y + bar.height + 1, bar.y + bar.height + 11,
                Bgr(PaletteColor(palette, 0.0)));
  const auto ticks = NiceTicks(range, 6);
  const double step = ticks.size() > 1 ? ticks[1] - ticks[0] : 1.0;
  auto y_of = [&](double v) {
    return bar.y + static_cast<int>(std::lround((1.0 - Normalised(v, range)) * (bar.height - 1)));
  };
  for (double v : ticks) {
    const int y = y_of(v);
    cv::line(img, {bar.x + bar.width, y}, {bar.x + bar.width + 4, y}, kInk);
    Text(img, Format(v, step), {bar.x + bar.width + 7, y + 5}, 0.42);
  }
  for (double v : marks) {
    if (v < range.min || v > range.max) continue;
    const int y = y_of(v);
    cv::line(img, {bar.x - 6, y}, {bar.x + bar.width + 5, y}, cv::Scalar(0, 0, 0), 2);
    const std::vector<cv::Point> pointer = {
        {bar.x - 13, y - 5}, {bar.x - 13, y + 5}, {bar.x - 6, y}};
    cv::fillConvexPoly(img, pointer, cv::Scalar(0, 0, 0), cv::LINE_AA);
  }
  Text(img, unit, {bar.x + bar.width + 6, bar.y - 14}, 0.45);
}

}  // namespace

RangeClipping ClippingOf(const std::vector<double>& values, const ValueRange& range) {
  RangeClipping c;
  for (double v : values) {
    if (!std::isfinite(v)) continue;
    ++c.finite;
    c.below += v < range.min;
    c.above += v > range.max;
    if (!(v >= c.lowest)) c.lowest = v;
    if (!(v <= c.highest)) c.highest = v;
  }
  return c;
}

namespace {

// Lines under a map or histogram naming what its scale leaves out, e.g. "above the scale: 12
// points, highest 0.44 D".
std::vector<std::string> ClippingLines(const RangeClipping& c,
                                       const std::string& unit,
                                       const char* what) {
  std::vector<std::string> lines;
  const double step = std::max(std::abs(c.highest), std::abs(c.lowest)) < 10 ? 0.001 : 0.1;
  if (c.above > 0)
    lines.push_back(Str("above the scale", what, ": ", c.above, c.above == 1 ? " point" : " points",
                        ", highest ", Format(c.highest, step), " ", unit));
  if (c.below > 0)
    lines.push_back(Str("below the scale", what, ": ", c.below, c.below == 1 ? " point" : " points",
                        ", lowest ", Format(c.lowest, step), " ", unit));
  return lines;
}

// The field over the mesh at `scale` pixels per mm about the xy point `c`, into a side x side
// image of doubles, barycentric within each triangle; NaN marks "no surface".
cv::Mat RasteriseField(const Mesh& mesh, const std::vector<double>& values, int side,
                       const Vec3& c, double scale) {
  auto to_px = [&](const Vec3& v) {
    return Eigen::Vector2d(side / 2.0 + (v.x() - c.x()) * scale,
                           side / 2.0 - (v.y() - c.y()) * scale);
  };
  cv::Mat field(side, side, CV_64F, cv::Scalar(std::numeric_limits<double>::quiet_NaN()));
  for (const auto& t : mesh.triangles) {
    const double v0 = values[t[0]], v1 = values[t[1]], v2 = values[t[2]];
    if (!std::isfinite(v0) || !std::isfinite(v1) || !std::isfinite(v2)) continue;
    const Eigen::Vector2d a = to_px(mesh.vertices[t[0]]);
    const Eigen::Vector2d b = to_px(mesh.vertices[t[1]]);
    const Eigen::Vector2d d = to_px(mesh.vertices[t[2]]);
    const double det = (b - a).x() * (d - a).y() - (b - a).y() * (d - a).x();
    if (std::abs(det) < 1e-12) continue;
    const int x0 = std::max(0, static_cast<int>(std::floor(std::min({a.x(), b.x(), d.x()}))));
    const int x1 = std::min(side - 1, static_cast<int>(std::ceil(std::max({a.x(), b.x(), d.x()}))));
    const int y0 = std::max(0, static_cast<int>(std::floor(std::min({a.y(), b.y(), d.y()}))));
    const int y1 = std::min(side - 1, static_cast<int>(std::ceil(std::max({a.y(), b.y(), d.y()}))));
    // The barycentric weights are linear in the pixel: stepped along a row instead of solved at
    // every pixel (five maps of some 160 000 pixels each).
    const double inv = 1.0 / det;
    const double l1_dx = (d - a).y() * inv, l1_dy = -(d - a).x() * inv;
    const double l2_dx = -(b - a).y() * inv, l2_dy = (b - a).x() * inv;
    for (int y = y0; y <= y1; ++y) {
      const double qx = x0 + 0.5 - a.x(), qy = y + 0.5 - a.y();
      double l1 = qx * l1_dx + qy * l1_dy, l2 = qx * l2_dx + qy * l2_dy;
      double* row = field.ptr<double>(y);
      for (int x = x0; x <= x1; ++x, l1 += l1_dx, l2 += l2_dx) {
        const double l0 = 1.0 - l1 - l2;
        if (l0 < -1e-9 || l1 < -1e-9 || l2 < -1e-9) continue;
        row[x] = l0 * v0 + l1 * v1 + l2 * v2;
      }
    }
  }
  return field;
}

// Notes under a map or histogram, wrapped to the cell, a line every 19 px below `y` (text drawn
// `dy` px lower); what does not fit above the cell's bottom is left out.
void DrawNotes(cv::Mat& cell, const std::vector<std::string>& notes, int x, int y, int dy) {
  for (const std::string& note : notes)
    for (const std::string& line : WrapLabel(note, cell.cols - 20, 0.42)) {
      y += 19;
      if (y > cell.rows - 4) return;
      Text(cell, line, {x, y + dy}, 0.42);
    }
}

// The field smoothed with a Gaussian of `sigma_px` that leaves holes out (each pixel the
// weighted mean of its surface neighbours), NaN where there is no surface, so that iso-lines
// follow the field and not the jitter of its vertices.
cv::Mat SmoothedField(const cv::Mat& field, double sigma_px) {
  cv::Mat value(field.size(), CV_32F), weight(field.size(), CV_32F);
  for (int y = 0; y < field.rows; ++y)
    for (int x = 0; x < field.cols; ++x) {
      const double v = field.at<double>(y, x);
      const bool on = std::isfinite(v);
      value.at<float>(y, x) = on ? static_cast<float>(v) : 0.0f;
      weight.at<float>(y, x) = on ? 1.0f : 0.0f;
    }
  cv::GaussianBlur(value, value, cv::Size(0, 0), sigma_px, sigma_px, cv::BORDER_CONSTANT);
  cv::GaussianBlur(weight, weight, cv::Size(0, 0), sigma_px, sigma_px, cv::BORDER_CONSTANT);
  cv::Mat out(field.size(), CV_64F);
  for (int y = 0; y < field.rows; ++y)
    for (int x = 0; x < field.cols; ++x)
      out.at<double>(y, x) = std::isfinite(field.at<double>(y, x)) && weight.at<float>(y, x) > 1e-3f
                                 ? value.at<float>(y, x) / weight.at<float>(y, x)
                                 : std::numeric_limits<double>::quiet_NaN();
  return out;
}

// The median edge length of the mesh, mm (0 for a mesh without triangles).
double MedianEdgeMm(const Mesh& mesh) {
  std::vector<double> edges;
  edges.reserve(mesh.triangles.size());
  for (const auto& t : mesh.triangles)
    edges.push_back((mesh.vertices[t[0]] - mesh.vertices[t[1]]).head<2>().norm());
  return edges.empty() ? 0.0 : Median(std::move(edges));
}

// Iso-lines every `step` into `roi`: a pixel is on one where the level index of the smoothed
// field changes to its right or lower neighbour. Where the field is flat to within 2 % of the
// step over a few pixels (a zone whose value sits on a level, like a spherical distance zone
// exactly at 5.00 D) the crossing is numerical ripple, not a line: it is not drawn; nor where the
// field's gradient is under 2 `noise` per mm (`px_per_mm` pixels), where the line's place would
// be uncertain by more than half a mm.
void DrawIsoLines(cv::Mat& roi, const cv::Mat& field, double step, double noise, double px_per_mm) {
  const int side = field.rows;
  auto level = [&](double v) { return static_cast<long>(std::floor(v / step)); };
  auto at = [&](int y, int x) {
    return (x >= 0 && y >= 0 && x < side && y < side) ? field.at<double>(y, x)
                                                      : std::numeric_limits<double>::quiet_NaN();
  };
  for (int y = 0; y + 1 < side; ++y)
    for (int x = 0; x + 1 < side; ++x) {
      const double v = field.at<double>(y, x);
      if (!std::isfinite(v)) continue;
      const double r = at(y, x + 1), d = at(y + 1, x);
      if (!((std::isfinite(r) && level(r) != level(v)) ||
            (std::isfinite(d) && level(d) != level(v))))
        continue;
      double lo = v, hi = v;
      for (int dy = -2; dy <= 2; ++dy)
        for (int dx = -2; dx <= 2; ++dx) {
          const double w = at(y + dy, x + dx);
          if (std::isfinite(w)) lo = std::min(lo, w), hi = std::max(hi, w);
        }
      if (hi - lo < 0.02 * step) continue;
      if (noise > 0) {
        const double gx = 0.5 * (at(y, x + 1) - at(y, x - 1)),
                     gy = 0.5 * (at(y + 1, x) - at(y - 1, x));
        const double g = std::isfinite(gx) && std::isfinite(gy) ? std::hypot(gx, gy)
                         : std::isfinite(gx)                    ? std::abs(gx)
                                                                : std::abs(gy);
        if (!(g * px_per_mm >= 2.0 * noise)) continue;
      }
      roi.at<cv::Vec3b>(y, x) = cv::Vec3b(40, 40, 40);
    }
}

// The field's colours into `roi`; values beyond the range in the end colours, hatched with
// diagonal lines in black or white (whichever stands out from that end's colour).
void PaintField(cv::Mat& roi, const cv::Mat& field, const MapPanel& p) {
  auto hatch = [&](double t) {
    const Rgb c = PaletteColor(p.palette, t);
    return 0.299 * c.r + 0.587 * c.g + 0.114 * c.b > 128 ? cv::Vec3b(0, 0, 0)
                                                         : cv::Vec3b(255, 255, 255);
  };
  const cv::Vec3b hatch_high = hatch(1.0), hatch_low = hatch(0.0);
  for (int y = 0; y < roi.rows; ++y)
    for (int x = 0; x < roi.cols; ++x) {
      const double v = field.at<double>(y, x);
      if (!std::isfinite(v)) continue;
      const bool out = v > p.range.max || v < p.range.min;
      if (out && (x + y) % 6 == 0) {
        roi.at<cv::Vec3b>(y, x) = v > p.range.max ? hatch_high : hatch_low;
        continue;
      }
      const Rgb col = PaletteColor(p.palette, Normalised(v, p.range));
      roi.at<cv::Vec3b>(y, x) = cv::Vec3b(col.b, col.g, col.r);
    }
}

// The field inside the outline `clip_mm` only, the pixels inside it that no triangle reached
// filled from their drawn neighbours (each pass one pixel further, up to `fill_px` passes).
void ClipField(cv::Mat& field, const MapPanel& p, const MapFrame& frame, const cv::Point& offset,
               int fill_px) {
  if (p.clip_mm.size() < 3) return;
  std::vector<cv::Point> outline;
  for (const Vec2& q : p.clip_mm) {
    const Vec2 px = frame.ToPixel(q);
    // Sub-pixel outline (4 fractional bits), in the field's pixels.
    outline.emplace_back(static_cast<int>(std::lround((px.x() - offset.x - 0.5) * 16)),
                         static_cast<int>(std::lround((px.y() - offset.y - 0.5) * 16)));
  }
  cv::Mat inside(field.size(), CV_8U, cv::Scalar(0));
  cv::fillPoly(inside, std::vector<std::vector<cv::Point>>{outline}, cv::Scalar(255), cv::LINE_8,
               4);
  for (int pass = 0; pass < fill_px; ++pass) {
    cv::Mat next = field.clone();
    int filled = 0;
    for (int y = 0; y < field.rows; ++y)
      for (int x = 0; x < field.cols; ++x) {
        if (!inside.at<uint8_t>(y, x) || std::isfinite(field.at<double>(y, x))) continue;
        double sum = 0;
        int n = 0;
        static constexpr int kDx[4] = {-1, 1, 0, 0}, kDy[4] = {0, 0, -1, 1};
        for (int k = 0; k < 4; ++k) {
          const int xx = x + kDx[k], yy = y + kDy[k];
          if (xx < 0 || yy < 0 || xx >= field.cols || yy >= field.rows) continue;
          const double v = field.at<double>(yy, xx);
          if (std::isfinite(v)) sum += v, ++n;
        }
        if (n > 0) next.at<double>(y, x) = sum / n, ++filled;
      }
    field = next;
    if (filled == 0) break;
  }
  field.setTo(cv::Scalar(std::numeric_limits<double>::quiet_NaN()), inside == 0);
}

// Ticks and labels in mm along the bottom and left edges of the map's `area` (a nice step of
// about 6 ticks), x to the right and y up; the labels outside the area.
void DrawMmAxes(cv::Mat& cell, const cv::Rect& area, const MapFrame& frame) {
  const double x0 = frame.centre_mm.x() - (frame.centre_px.x() - area.x) / frame.px_per_mm;
  const double x1 = x0 + area.width / frame.px_per_mm;
  const double y1 = frame.centre_mm.y() + (frame.centre_px.y() - area.y) / frame.px_per_mm;
  const double y0 = y1 - area.height / frame.px_per_mm;
  const std::vector<double> xs = NiceTicks({x0, x1}, 7), ys = NiceTicks({y0, y1}, 7);
  const double step = xs.size() > 1 ? xs[1] - xs[0] : 1.0;
  for (double x : xs) {
    if (x < x0 || x > x1) continue;
    const int px = static_cast<int>(std::lround(frame.ToPixel(Vec2(x, 0)).x()));
    cv::line(cell, {px, area.y + area.height}, {px, area.y + area.height + 4}, kInk);
    const std::string label = Format(std::abs(x) < 1e-9 ? 0.0 : x, step);
    Text(cell, label, {px - TextWidth(label, 0.4) / 2, area.y + area.height + 17}, 0.4);
  }
  for (double y : ys) {
    if (y < y0 || y > y1) continue;
    const int py = static_cast<int>(std::lround(frame.ToPixel(Vec2(0, y)).y()));
    cv::line(cell, {area.x - 4, py}, {area.x, py}, kInk);
    const std::string label = Format(std::abs(y) < 1e-9 ? 0.0 : y, step);
    Text(cell, label, {area.x - 6 - TextWidth(label, 0.4), py + 5}, 0.4);
  }
  Text(cell, "mm", {area.x + area.width + 14, area.y + area.height + 17}, 0.4);
}

// The edged lens's outline (issue 30) over a map: a closed dark-blue polygon, clipped to the
// map's area.
void DrawOutline(cv::Mat& cell, const cv::Rect& area, const MapFrame& frame,
                 const std::vector<Vec2>& outline_mm) {
  std::vector<cv::Point> px;
  for (const Vec2& v : outline_mm) {
    const Vec2 q = frame.ToPixel(v);
    px.emplace_back(static_cast<int>(std::lround(q.x())) - area.x,
                    static_cast<int>(std::lround(q.y())) - area.y);
  }
  cv::Mat roi = cell(area);
  cv::polylines(roi, px, true, cv::Scalar(140, 40, 0), 2, cv::LINE_AA);
}

void DrawMap(cv::Mat& cell, const MapPanel& p) {
  if (!p.mesh) throw InvalidInputError("map panel '" + p.title + "' has no mesh");
  const Mesh& mesh = *p.mesh;
  if (p.values.size() != mesh.NumVertices())
    throw InvalidInputError(Str("map panel '", p.title, "': ", p.values.size(), " values for ",
                                mesh.NumVertices(), " vertices"));
  Title(cell, p.title);
  // Room for the mm axes' labels on the left and below when drawn.
  const int left = p.mm_axes ? 44 : 10, below = p.mm_axes ? 20 : 0;
  const int side = std::min(cell.cols - 110 - left, cell.rows - 100 - below);
  const cv::Rect area(left, 40, side, side);
  const Aabb box = mesh.Bounds();
  if (box.Empty()) return;
  const double extent = std::max({box.Extent().x(), box.Extent().y(), 1e-9});
  const double scale = (side - 8) / extent;  // pixels per mm
  const Vec3 c = box.Center();
  const MapFrame frame{scale, Vec2(c.x(), c.y()), Vec2(area.x + side / 2.0, area.y + side / 2.0)};
  cv::Mat field = RasteriseField(mesh, p.values, side, c, scale);
  ClipField(field, p, frame, area.tl(),
            static_cast<int>(std::ceil(p.clip_fill_mm * scale)) + 1);
  cv::Mat roi = cell(area);
  roi.setTo(cv::Scalar(245, 245, 245));
  PaintField(roi, field, p);
  if (p.iso_step > 0)
    DrawIsoLines(roi, SmoothedField(field, std::clamp(0.5 * MedianEdgeMm(mesh) * scale, 1.0, 6.0)),
                 p.iso_step, p.noise, scale);
  cv::rectangle(cell, area, kGrey, 1);
  if (p.mm_axes) DrawMmAxes(cell, area, frame);
  // Optical axis cross-hair and a 10 mm scale bar, so distances can be read off the map.
  const Vec2 o = frame.ToPixel(Vec2(0, 0));
  const cv::Point oc(static_cast<int>(o.x()), static_cast<int>(o.y()));
  if (area.contains(oc)) {
    cv::line(cell, {oc.x - 6, oc.y}, {oc.x + 6, oc.y}, kInk, 1);
    cv::line(cell, {oc.x, oc.y - 6}, {oc.x, oc.y + 6}, kInk, 1);
  }
  for (const Vec2& f : p.flagged_mm) {
    const Vec2 q = frame.ToPixel(f);
    const cv::Point fc(static_cast<int>(std::lround(q.x())), static_cast<int>(std::lround(q.y())));
    cv::line(cell, {fc.x - 3, fc.y - 3}, {fc.x + 3, fc.y + 3}, kInk, 1, cv::LINE_AA);
    cv::line(cell, {fc.x - 3, fc.y + 3}, {fc.x + 3, fc.y - 3}, kInk, 1, cv::LINE_AA);
  }
  if (!p.outline_mm.empty()) DrawOutline(cell, area, frame, p.outline_mm);
  if (!p.points.empty())
    MarkReferencePoints(ImageView{cell.data, cell.cols, cell.rows, cell.step, true}, frame,
                        p.points);
  const int bar_px = static_cast<int>(std::lround(10.0 * scale));
  int y = area.y + side + 14 + below;
  cv::line(cell, {area.x, y}, {area.x + bar_px, y}, kInk, 2);
  Text(cell, "10 mm   (seen from +z: x right, y up)", {area.x + bar_px + 8, y + 5}, 0.42);
  const RangeClipping clipping = p.clipping ? *p.clipping : ClippingOf(p.values, p.range);
  std::vector<std::string> notes = ClippingLines(clipping, p.unit, " (hatched)");
  if (!p.subset_note.empty()) notes.push_back(p.subset_note);
  if (!p.outline_mm.empty()) notes.push_back("blue line: the edged lens (the judged area)");
  if (!p.flagged_mm.empty())
    notes.push_back(Str("x: ", p.flagged_mm.size(), " ", p.flagged_label,
                        p.flagged_mm.size() == 1 ? "" : "s",
                        ", left out (no colour where a triangle touches one)"));
  DrawNotes(cell, notes, area.x, y, 5);
  DrawColourBar(cell, cv::Rect(area.x + side + 18, area.y + 16, 18, side - 32), p.range, p.palette,
                p.unit, p.marks, clipping);
}

void DrawHistogram(cv::Mat& cell, const HistogramPanel& p) {
  Title(cell, p.title);
  const cv::Rect plot(62, 50, cell.cols - 82, cell.rows - 130);
  const int bins = std::max(1, p.bins);
  std::vector<int> counts(bins, 0);
  for (double v : p.values) {
    if (!std::isfinite(v)) continue;
    const int b = std::clamp(static_cast<int>(std::floor(Normalised(v, p.range) * bins)), 0, bins - 1);
    ++counts[b];
  }
  const int peak = std::max(1, *std::max_element(counts.begin(), counts.end()));
  // The count axis: ticks at a nice whole step up to at least the tallest bar.
  std::vector<double> count_ticks = NiceTicks({0.0, static_cast<double>(peak)}, 4);
  const double count_step =
      std::max(1.0, count_ticks.size() > 1 ? count_ticks[1] - count_ticks[0] : 1.0);
  const double top = std::max(static_cast<double>(peak), count_ticks.back());
  auto y_of_count = [&](double n) {
    return plot.y + plot.height - static_cast<int>(std::lround(n / top * plot.height));
  };
  for (double n = 0; n <= top + 1e-9; n += count_step) {
    const int y = y_of_count(n);
    cv::line(cell, {plot.x - 4, y}, {plot.x, y}, kInk);
    cv::line(cell, {plot.x + 1, y}, {plot.x + plot.width - 1, y}, cv::Scalar(235, 235, 235));
    const std::string label = Format(n, 1.0);
    Text(cell, label, {plot.x - 7 - TextWidth(label, 0.42), y + 5}, 0.42);
  }
  Text(cell, "count", {plot.x - TextWidth("count", 0.42) / 2, plot.y - 10}, 0.42);
  // Each bar in its value's colour, outlined so that bars near zero (white) show on white.
  for (int b = 0; b < bins; ++b) {
    const int y = y_of_count(counts[b]);
    const int x0 = plot.x + b * plot.width / bins, x1 = plot.x + (b + 1) * plot.width / bins - 1;
    if (counts[b] == 0) continue;
    const cv::Rect bar(x0, y, std::max(1, x1 - x0), std::max(1, plot.y + plot.height - y));
    cv::rectangle(cell, bar, Bgr(PaletteColor(p.palette, (b + 0.5) / bins)), cv::FILLED);
    cv::rectangle(cell, bar, cv::Scalar(110, 110, 110), 1);
  }
  cv::rectangle(cell, plot, kGrey, 1);
  const auto ticks = NiceTicks(p.range, 6);
  const double step = ticks.size() > 1 ? ticks[1] - ticks[0] : 1.0;
  for (double v : ticks) {
    const int x = plot.x + static_cast<int>(std::lround(Normalised(v, p.range) * plot.width));
    cv::line(cell, {x, plot.y + plot.height}, {x, plot.y + plot.height + 4}, kInk);
    const std::string label = Format(v, step);
    Text(cell, label, {x - TextWidth(label, 0.42) / 2, plot.y + plot.height + 20}, 0.42);
  }
  for (double v : p.marks) {
    if (v < p.range.min || v > p.range.max) continue;
    const int x = plot.x + static_cast<int>(std::lround(Normalised(v, p.range) * plot.width));
    for (int y = plot.y; y < plot.y + plot.height; y += 8) cv::line(cell, {x, y}, {x, y + 4}, kInk, 2);
  }
  Text(cell, p.unit,
       {plot.x + plot.width / 2 - TextWidth(p.unit, 0.45) / 2, plot.y + plot.height + 42}, 0.45);
  DrawNotes(cell, ClippingLines(ClippingOf(p.values, p.range), p.unit, " (counted in the end bin)"),
            10, plot.y + plot.height + 42, 0);
}

// One row of a text panel, wrapped into its two columns.
struct WrappedRow {
  std::vector<std::string> label, value;
  size_t Lines() const { return std::max(label.size(), value.size()); }
};

void DrawText(cv::Mat& cell, const TextPanel& p) {
  Title(cell, p.title);
  // The label column as wide as the widest label (at most 55 % of the cell), the values the rest.
  int widest = 0;
  for (const auto& row : p.rows) widest = std::max(widest, TextWidth(row.first, kBodyTextScale));
  const int label_x = 14, top = 54;
  const int value_x = label_x + std::min(widest + 14, static_cast<int>(0.55 * cell.cols));
  // The largest of a few sizes at which every row fits; at the smallest, the rows that still do
  // not fit are counted in the last line instead.
  std::vector<WrappedRow> rows;
  double scale = kBodyTextScale;
  int line_h = 24;
  for (double s : {kBodyTextScale, 0.44, 0.40, 0.36}) {
    scale = s;
    line_h = static_cast<int>(std::lround(50 * s));
    rows.clear();
    size_t lines = 0;
    for (const auto& [label, value] : p.rows) {
      rows.push_back({WrapLabel(label, value_x - label_x - 8, s),
                      WrapLabel(value, cell.cols - value_x - 8, s)});
      lines += rows.back().Lines();
    }
    if (top + static_cast<int>(lines - 1) * line_h <= cell.rows - 8) break;
  }
  // The rows that fit whole; when some do not, the last line that fits says how many.
  const int bottom = cell.rows - 8;
  std::vector<int> row_y(rows.size() + 1, top);
  for (size_t r = 0; r < rows.size(); ++r)
    row_y[r + 1] = row_y[r] + static_cast<int>(rows[r].Lines()) * line_h;
  size_t shown = rows.size();
  while (shown > 0 && row_y[shown] - line_h > bottom) --shown;
  if (shown < rows.size())
    while (shown > 0 && row_y[shown] > bottom) --shown;
  for (size_t r = 0; r < shown; ++r) {
    for (size_t i = 0; i < rows[r].label.size(); ++i)
      Text(cell, rows[r].label[i], {label_x, row_y[r] + line_h * static_cast<int>(i)}, scale,
           cv::Scalar(90, 90, 90));
    for (size_t i = 0; i < rows[r].value.size(); ++i)
      Text(cell, rows[r].value[i], {value_x, row_y[r] + line_h * static_cast<int>(i)}, scale);
  }
  if (shown < rows.size())
    Text(cell, Str("... ", rows.size() - shown, " more rows not shown"), {label_x, row_y[shown]},
         scale, kGrey);
}

// The top of an image panel's picture in its cell, and the height the picture is drawn at in a
// cell `width` x `height` (scaled down to fit, never up).
constexpr int kImageTop = 36;
int ImageDrawnHeight(const ImagePanel& p, int width, int height) {
  if (p.width <= 0 || p.height <= 0) return 0;
  const double scale =
      std::min({1.0, (width - 8.0) / p.width, (height - kImageTop - 4.0) / p.height});
  return std::max(1, static_cast<int>(p.height * scale));
}

void DrawImage(cv::Mat& cell, const ImagePanel& p) {
  Title(cell, p.title);
  if (p.width <= 0 || p.height <= 0 || p.rgb.size() != static_cast<size_t>(p.width) * p.height * 3)
    return;
  cv::Mat rgb(p.height, p.width, CV_8UC3, const_cast<uint8_t*>(p.rgb.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  const int top = kImageTop;
  const double scale = std::min({1.0, (cell.cols - 8.0) / p.width, (cell.rows - top - 4.0) / p.height});
  cv::Mat fitted;
  cv::resize(bgr, fitted, cv::Size(std::max(1, static_cast<int>(p.width * scale)),
                                   std::max(1, static_cast<int>(p.height * scale))),
             0, 0, cv::INTER_AREA);
  fitted.copyTo(cell(cv::Rect(4, top, fitted.cols, fitted.rows)));
  // The picture's text, scaled with it, into the recording of the page (if any) as if drawn here.
  if (p.text.empty()) return;
  std::vector<TextRun> placed;
  for (const TextRun& run : p.text) {
    const float s = static_cast<float>(fitted.cols) / static_cast<float>(p.width);
    placed.push_back({run.text, 4 + s * run.x, top + s * run.y, s * run.size, s * run.width});
  }
  RecordPlacedText(cell, placed);
}

}  // namespace

std::vector<PanelPlace> PanelPlaces(const Page& page) {
  const int columns = std::max(1, page.columns);
  std::vector<PanelPlace> places;
  int column = 0, row = 0;
  for (const Panel& panel : page.panels) {
    const auto* image = std::get_if<ImagePanel>(&panel);
    const int span = std::clamp(image ? image->columns : 1, 1, columns);
    if (column + span > columns) column = 0, ++row;
    places.push_back({column, row, span, 0, 0});
    column += span;
  }
  // Each row's height, then its top.
  std::vector<int> height(places.empty() ? 0 : places.back().row + 1, 0);
  std::vector<bool> pictures_only(height.size(), true);
  for (size_t i = 0; i < places.size(); ++i) {
    const auto* image = std::get_if<ImagePanel>(&page.panels[i]);
    int& h = height[places[i].row];
    if (!image) {
      pictures_only[places[i].row] = false;
      continue;
    }
    h = std::max(h, kImageTop + ImageDrawnHeight(*image, places[i].span * page.panel_px,
                                                 page.panel_px) + 8);
  }
  std::vector<int> top(height.size(), 0);
  for (size_t r = 0; r < height.size(); ++r) {
    if (!pictures_only[r]) height[r] = page.panel_px;
    height[r] = std::min(height[r], page.panel_px);
    if (r > 0) top[r] = top[r - 1] + height[r - 1];
  }
  for (PanelPlace& p : places) p.y = top[p.row], p.height = height[p.row];
  return places;
}

Image RenderPage(const Page& page) {
  const int columns = std::max(1, page.columns);
  const std::vector<PanelPlace> places = PanelPlaces(page);
  const int panels_h = places.empty() ? 0 : places.back().y + places.back().height;
  const int width = columns * page.panel_px;
  // Header lines too long for the page are wrapped, the title shrunk to fit its band.
  std::vector<std::string> header;
  for (const std::string& line : page.header_lines)
    for (std::string& part : WrapLabel(line, width - 24, 0.5)) header.push_back(std::move(part));
  const int header_h = 56 + 22 * static_cast<int>(header.size());
  // Drawn (in OpenCV's BGR order) into the returned image's own pixels, turned to RGB in place at
  // the end: one page-sized buffer, not two (10 MB each, fresh memory).
  const int height = header_h + panels_h + 10;
  Image out{width, height, std::vector<uint8_t>(3 * size_t(width) * size_t(height))};
  cv::Mat img(height, width, CV_8UC3, out.rgb.data());
  img.setTo(kWhite);
  // The text drawn on the page, for the PDF's text layer: the header's here, each panel's on
  // the thread that draws it, joined in the panels' order.
  std::vector<std::vector<TextRun>> panel_text(page.panels.size());
  const TextRecording header_text(out.text, out.rgb.data(), width, height, 3 * size_t(width));
  cv::rectangle(img, cv::Rect(0, 0, img.cols, 44), Bgr(page.header_color), cv::FILLED);
  Text(img, page.title, {12, 31}, FitLabelScale(page.title, width - 24, 0.85, 0.4, 2), kWhite, 2);
  for (size_t i = 0; i < header.size(); ++i)
    Text(img, header[i], {12, 66 + 22 * static_cast<int>(i)}, 0.5);
  // The panels are drawn in parallel, one per call: each into its own cell, a disjoint region of
  // the page (OpenCV clips a drawing to the cell's view).
  ParallelFor(page.panels.size(), [&](size_t begin, size_t end) {
    for (size_t i = begin; i < end; ++i) {
      const PanelPlace& at = places[i];
      cv::Mat cell = img(cv::Rect(at.column * page.panel_px, header_h + at.y,
                                  at.span * page.panel_px, at.height));
      const TextRecording text(panel_text[i], out.rgb.data(), width, height, 3 * size_t(width));
      std::visit(
          [&](const auto& panel) {
            using T = std::decay_t<decltype(panel)>;
            if constexpr (std::is_same_v<T, MapPanel>) DrawMap(cell, panel);
            else if constexpr (std::is_same_v<T, HistogramPanel>) DrawHistogram(cell, panel);
            else if constexpr (std::is_same_v<T, TextPanel>) DrawText(cell, panel);
            else if constexpr (std::is_same_v<T, ImagePanel>) DrawImage(cell, panel);
            else if constexpr (std::is_same_v<T, ZernikePanel>)
              DrawZernikeChart(panel.chart, cell, 0, 0, cell.cols, cell.rows);
            else DrawPlacementPanel(cell, PixelRegion{0, 0, cell.cols, cell.rows}, panel.data);
          },
          page.panels[i]);
    }
  }, {.min_items_per_thread = 1, .chunk = 1});
  for (std::vector<TextRun>& runs : panel_text)
    out.text.insert(out.text.end(), std::make_move_iterator(runs.begin()),
                    std::make_move_iterator(runs.end()));
  cv::cvtColor(img, img, cv::COLOR_BGR2RGB);
  return out;
}

PixelRows RowsOf(const Image& image) {
  return PixelRows{image.rgb.data(), image.width, image.height, 3 * size_t(image.width),
                   ChannelOrder::kRgb, &image.text};
}

void WritePagePng(const Page& page, const std::filesystem::path& png_path) {
  WritePngFile(RowsOf(RenderPage(page)), png_path);
}

void WriteMapThumbnailPng(const MapPanel& panel, int size_px, const std::filesystem::path& png_path) {
  if (!panel.mesh) throw InvalidInputError("thumbnail '" + panel.title + "' has no mesh");
  if (size_px < 16 || size_px > 4096)
    throw InvalidInputError(Str("thumbnail size must be 16 to 4096 px, got ", size_px));
  const Mesh& mesh = *panel.mesh;
  if (panel.values.size() != mesh.NumVertices())
    throw InvalidInputError(Str("thumbnail '", panel.title, "': ", panel.values.size(),
                                " values for ", mesh.NumVertices(), " vertices"));
  cv::Mat img(size_px, size_px, CV_8UC3, cv::Scalar(245, 245, 245));
  const Aabb box = mesh.Bounds();
  if (!box.Empty()) {
    const double extent = std::max({box.Extent().x(), box.Extent().y(), 1e-9});
    const cv::Mat field =
        RasteriseField(mesh, panel.values, size_px, box.Center(), (size_px - 4) / extent);
    for (int y = 0; y < size_px; ++y)
      for (int x = 0; x < size_px; ++x) {
        const double v = field.at<double>(y, x);
        if (!std::isfinite(v)) continue;
        const Rgb col = PaletteColor(panel.palette, Normalised(v, panel.range));
        img.at<cv::Vec3b>(y, x) = cv::Vec3b(col.b, col.g, col.r);
      }
  }
  WritePngFile(PixelRows{img.data, img.cols, img.rows, img.step, ChannelOrder::kBgr}, png_path);
}

}  // namespace lensqc::reports
