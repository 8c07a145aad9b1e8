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

// Vertical colour bar with ticks and marks, its top-left corner at `at`.
void DrawColourBar(cv::Mat& img, cv::Rect bar, const ValueRange& range, Palette palette,
                   const std::string& unit, const std::vector<double>& marks) {
  for (int y = 0; y < bar.height; ++y) {
    const double t = 1.0 - (y + 0.5) / bar.height;
    cv::line(img, {bar.x, bar.y + y}, {bar.x + bar.width - 1, bar.y + y},
             Bgr(PaletteColor(palette, t)));
  }
  cv::rectangle(img, bar, kInk, 1);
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
    cv::line(img, {bar.x - 4, y}, {bar.x + bar.width + 3, y}, cv::Scalar(0, 0, 0), 2);
  }
  Text(img, unit, {bar.x - 2, bar.y - 8}, 0.45);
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
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const Eigen::Vector2d q(x + 0.5, y + 0.5);
        const double l1 = ((q - a).x() * (d - a).y() - (q - a).y() * (d - a).x()) / det;
        const double l2 = ((b - a).x() * (q - a).y() - (b - a).y() * (q - a).x()) / det;
        const double l0 = 1.0 - l1 - l2;
        if (l0 < -1e-9 || l1 < -1e-9 || l2 < -1e-9) continue;
        field.at<double>(y, x) = l0 * v0 + l1 * v1 + l2 * v2;
      }
  }
  return field;
}

void DrawMap(cv::Mat& cell, const MapPanel& p) {
  if (!p.mesh) throw InvalidInputError("map panel '" + p.title + "' has no mesh");
  const Mesh& mesh = *p.mesh;
  if (p.values.size() != mesh.NumVertices())
    throw InvalidInputError(Str("map panel '", p.title, "': ", p.values.size(), " values for ",
                                mesh.NumVertices(), " vertices"));
  Text(cell, p.title, {10, 24}, 0.6, kInk, 1);
  const int side = std::min(cell.cols - 120, cell.rows - 60);
  const cv::Rect area(10, 40, side, side);
  const Aabb box = mesh.Bounds();
  if (box.Empty()) return;
  const double extent = std::max({box.Extent().x(), box.Extent().y(), 1e-9});
  const double scale = (side - 8) / extent;  // pixels per mm
  const Vec3 c = box.Center();
  auto to_px = [&](const Vec3& v) {
    return Eigen::Vector2d(area.x + side / 2.0 + (v.x() - c.x()) * scale,
                           area.y + side / 2.0 - (v.y() - c.y()) * scale);
  };
  const cv::Mat field = RasteriseField(mesh, p.values, side, c, scale);
  cv::Mat roi = cell(area);
  roi.setTo(cv::Scalar(245, 245, 245));
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x) {
      const double v = field.at<double>(y, x);
      if (std::isfinite(v))
        roi.at<cv::Vec3b>(y, x) = [&] {
          const Rgb col = PaletteColor(p.palette, Normalised(v, p.range));
          return cv::Vec3b(col.b, col.g, col.r);
        }();
    }
  if (p.iso_step > 0) {
    // A pixel is on an iso-line where the level index changes to its right or lower neighbour.
    // Where the field is flat to within 2 % of the step over a few pixels (a zone whose value
    // sits on a level, like a spherical distance zone exactly at 5.00 D) the crossing is
    // numerical ripple, not a line: it is not drawn.
    auto level = [&](double v) { return static_cast<long>(std::floor(v / p.iso_step)); };
    auto at = [&](int y, int x) {
      return (x < side && y < side) ? field.at<double>(y, x)
                                    : std::numeric_limits<double>::quiet_NaN();
    };
    for (int y = 0; y + 1 < side; ++y)
      for (int x = 0; x + 1 < side; ++x) {
        const double v = field.at<double>(y, x);
        if (!std::isfinite(v)) continue;
        const double r = at(y, x + 1), d = at(y + 1, x);
        if (!((std::isfinite(r) && level(r) != level(v)) || (std::isfinite(d) && level(d) != level(v))))
          continue;
        double lo = v, hi = v;
        for (int dy = -2; dy <= 2; ++dy)
          for (int dx = -2; dx <= 2; ++dx) {
            const double w = (y + dy >= 0 && x + dx >= 0) ? at(y + dy, x + dx) : v;
            if (std::isfinite(w)) lo = std::min(lo, w), hi = std::max(hi, w);
          }
        if (hi - lo < 0.02 * p.iso_step) continue;
        roi.at<cv::Vec3b>(y, x) = cv::Vec3b(40, 40, 40);
      }
  }
  cv::rectangle(cell, area, kGrey, 1);
  // Optical axis cross-hair and a 10 mm scale bar, so distances can be read off the map.
  const Eigen::Vector2d o = to_px(Vec3(0, 0, 0));
  if (area.contains(cv::Point(static_cast<int>(o.x()), static_cast<int>(o.y())))) {
    cv::line(cell, {static_cast<int>(o.x()) - 6, static_cast<int>(o.y())},
             {static_cast<int>(o.x()) + 6, static_cast<int>(o.y())}, kInk, 1);
    cv::line(cell, {static_cast<int>(o.x()), static_cast<int>(o.y()) - 6},
             {static_cast<int>(o.x()), static_cast<int>(o.y()) + 6}, kInk, 1);
  }
  if (!p.points.empty())
    MarkReferencePoints(ImageView{cell.data, cell.cols, cell.rows, cell.step, true},
                        MapFrame{scale, Vec2(c.x(), c.y()), Vec2(area.x + side / 2.0, area.y + side / 2.0)},
                        p.points);
  const int bar_px = static_cast<int>(std::lround(10.0 * scale));
  const int by = area.y + side + 14;
  cv::line(cell, {area.x, by}, {area.x + bar_px, by}, kInk, 2);
  Text(cell, "10 mm   (seen from +z: x right, y up)", {area.x + bar_px + 8, by + 5}, 0.42);
  DrawColourBar(cell, cv::Rect(area.x + side + 18, area.y + 10, 18, side - 20), p.range,
                p.palette, p.unit, p.marks);
}

void DrawHistogram(cv::Mat& cell, const HistogramPanel& p) {
  Text(cell, p.title, {10, 24}, 0.6);
  const cv::Rect plot(50, 50, cell.cols - 70, cell.rows - 110);
  const int bins = std::max(1, p.bins);
  std::vector<int> counts(bins, 0);
  for (double v : p.values) {
    if (!std::isfinite(v)) continue;
    const int b = std::clamp(static_cast<int>(std::floor(Normalised(v, p.range) * bins)), 0, bins - 1);
    ++counts[b];
  }
  const int peak = std::max(1, *std::max_element(counts.begin(), counts.end()));
  for (int b = 0; b < bins; ++b) {
    const int h = static_cast<int>(std::lround(static_cast<double>(counts[b]) / peak * plot.height));
    const int x0 = plot.x + b * plot.width / bins, x1 = plot.x + (b + 1) * plot.width / bins - 1;
    if (h > 0)
      cv::rectangle(cell, cv::Rect(x0, plot.y + plot.height - h, std::max(1, x1 - x0), h),
                    Bgr(PaletteColor(p.palette, (b + 0.5) / bins)), cv::FILLED);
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
  Text(cell, p.unit, {plot.x + plot.width / 2 - 10, plot.y + plot.height + 42}, 0.45);
  Text(cell, Str("tallest bar: ", peak), {plot.x + plot.width - TextWidth(Str("tallest bar: ", peak), 0.42), plot.y - 8}, 0.42, kGrey);
}

void DrawText(cv::Mat& cell, const TextPanel& p) {
  Text(cell, p.title, {10, 24}, 0.6);
  int y = 54;
  for (const auto& [label, value] : p.rows) {
    if (y > cell.rows - 8) break;
    Text(cell, label, {14, y}, 0.48, cv::Scalar(90, 90, 90));
    Text(cell, value, {cell.cols / 2 - 10, y}, 0.48);
    y += 24;
  }
}

void DrawImage(cv::Mat& cell, const ImagePanel& p) {
  Text(cell, p.title, {10, 24}, 0.6);
  if (p.width <= 0 || p.height <= 0 || p.rgb.size() != static_cast<size_t>(p.width) * p.height * 3)
    return;
  cv::Mat rgb(p.height, p.width, CV_8UC3, const_cast<uint8_t*>(p.rgb.data()));
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  const int top = 36;
  const double scale = std::min({1.0, (cell.cols - 8.0) / p.width, (cell.rows - top - 4.0) / p.height});
  cv::Mat fitted;
  cv::resize(bgr, fitted, cv::Size(std::max(1, static_cast<int>(p.width * scale)),
                                   std::max(1, static_cast<int>(p.height * scale))),
             0, 0, cv::INTER_AREA);
  fitted.copyTo(cell(cv::Rect(4, top, fitted.cols, fitted.rows)));
}

}  // namespace

Image RenderPage(const Page& page) {
  const int columns = std::max(1, page.columns);
  const int rows = static_cast<int>((page.panels.size() + columns - 1) / columns);
  const int header_h = 56 + 22 * static_cast<int>(page.header_lines.size());
  cv::Mat img(header_h + rows * page.panel_px + 10, columns * page.panel_px, CV_8UC3, kWhite);
  cv::rectangle(img, cv::Rect(0, 0, img.cols, 44), Bgr(page.header_color), cv::FILLED);
  Text(img, page.title, {12, 31}, 0.85, kWhite, 2);
  for (size_t i = 0; i < page.header_lines.size(); ++i)
    Text(img, page.header_lines[i], {12, 66 + 22 * static_cast<int>(i)}, 0.5);
  for (size_t i = 0; i < page.panels.size(); ++i) {
    const int r = static_cast<int>(i) / columns, c = static_cast<int>(i) % columns;
    cv::Mat cell = img(cv::Rect(c * page.panel_px, header_h + r * page.panel_px, page.panel_px,
                                page.panel_px));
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
  Image out{img.cols, img.rows, std::vector<uint8_t>(3 * size_t(img.cols) * size_t(img.rows))};
  cv::Mat rgb(img.rows, img.cols, CV_8UC3, out.rgb.data());
  cv::cvtColor(img, rgb, cv::COLOR_BGR2RGB);
  return out;
}

PixelRows RowsOf(const Image& image) {
  return PixelRows{image.rgb.data(), image.width, image.height, 3 * size_t(image.width),
                   ChannelOrder::kRgb};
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
