#include "reports/zernike_chart.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "reports/draw_text.h"
#include "reports/png.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "reports/colormap.h"

namespace lensqc::reports {
namespace {

const cv::Scalar kInk(30, 30, 30);
const cv::Scalar kGrey(200, 200, 200);

// ZernikeName without the characters OpenCV's Hershey fonts cannot draw.
std::string Ascii(const std::string& s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s.compare(i, 3, "\xC2\xB0/") == 0) {  // "0°/90°" reads "0/90 deg"
      out += '/';
      i += 2;
    } else if (s.compare(i, 2, "\xC2\xB0") == 0) {  // degree sign
      out += " deg";
      ++i;
    } else if (static_cast<unsigned char>(s[i]) < 0x80) {
      out += s[i];
    }
  }
  return out;
}

double NiceAbove(double v) {
  if (!(v > 0)) return 1.0;
  const double p = std::pow(10.0, std::floor(std::log10(v)));
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0})
    if (m * p >= v * (1 + 1e-9)) return m * p;
  return 10 * p;
}

int TextWidth(const std::string& s, double scale) {
  return LabelWidth(s, scale);
}

}  // namespace

ZernikeChart MakeZernikeChart(const ZernikeFit& fit) {
  ZernikeChart chart;
  for (int j = 0; j < static_cast<int>(fit.coefficients.size()); ++j)
    if (ZernikeIsNamed(j))
      chart.bars.push_back(
          {Str("j", j, "  ", Ascii(ZernikeName(j))), fit.coefficients[static_cast<size_t>(j)]});
  return chart;
}

std::vector<size_t> TickLabelsShown(const std::vector<int>& centres_px,
                                    const std::vector<int>& widths_px,
                                    size_t zero,
                                    int width_px,
                                    int gap_px) {
  const size_t n = std::min(centres_px.size(), widths_px.size());
  if (zero >= n) return {};
  const auto fits = [&](const std::vector<size_t>& shown) {
    int end = 0;
    for (size_t j = 0; j < shown.size(); ++j) {
      const size_t i = shown[j];
      const int left = centres_px[i] - widths_px[i] / 2, right = left + widths_px[i];
      if (left < 0 || right > width_px || (j > 0 && left < end + gap_px)) return false;
      end = right;
    }
    return true;
  };
  for (size_t k = 1; k < n; ++k) {
    std::vector<size_t> shown;
    for (size_t i = zero % k; i < n; i += k) shown.push_back(i);
    if (shown.size() > 1 && fits(shown)) return shown;
  }
  if (n > 1 && fits({0, n - 1})) return {0, n - 1};  // the ends give the scale
  if (fits({zero})) return {zero};
  return {};
}

void DrawZernikeChart(
    const ZernikeChart& chart, cv::Mat& image, int x, int y, int width, int height) {
  if (image.type() != CV_8UC3) throw InvalidInputError("Zernike chart: the image is not 8-bit BGR");
  if (width < 200 || height < 120 || x < 0 || y < 0 || x + width > image.cols ||
      y + height > image.rows)
    throw InvalidInputError(Str("Zernike chart: region ", width, " x ", height, " at (", x, ", ", y,
                                ") does not fit the ", image.cols, " x ", image.rows,
                                " image or is smaller than 200 x 120 px"));
  cv::Mat img = image(cv::Rect(x, y, width, height));
  img.setTo(cv::Scalar(255, 255, 255));
  const double scale = std::clamp(height / 900.0, 0.35, 0.55);
  const int line = static_cast<int>(std::round(30 * scale / 0.5));
  DrawLabel(img, chart.title, {8, line}, scale * 1.1, kInk, 1);
  double range = chart.range_um;
  if (!(range > 0)) {
    double largest = 0;
    for (const auto& b : chart.bars)
      if (std::isfinite(b.value_um)) largest = std::max(largest, std::abs(b.value_um));
    range = NiceAbove(largest);
  }
  int label_w = 0;
  for (const auto& b : chart.bars) label_w = std::max(label_w, TextWidth(b.label, scale));
  const int value_w = TextWidth("-00.000", scale);
  const int left = 8 + label_w + 8, right = width - value_w - 12;
  const int top = line + 14, bottom = height - line - 10;
  if (right - left < 40 || chart.bars.empty()) return;
  const double mid = 0.5 * (left + right);
  const auto px = [&](double v) {
    return static_cast<int>(
        std::lround(mid + std::clamp(v / range, -1.0, 1.0) * 0.5 * (right - left)));
  };
  // Axis: ticks and grid lines at a nice step.
  const std::vector<double> ticks = NiceTicks({-range, range}, 5);
  const double step = ticks.size() > 1 ? ticks[1] - ticks[0] : range;
  // On a narrow chart labels that would run into each other are left out, not overprinted, every
  // k-th from zero's so that they stay symmetric (TickLabelsShown).
  std::vector<int> centres, widths;
  std::vector<std::string> texts;
  size_t zero = 0;
  for (double t : ticks) {
    if (t < -range * (1 + 1e-9) || t > range * (1 + 1e-9)) continue;
    const int xx = px(t);
    cv::line(img, {xx, top}, {xx, bottom}, std::abs(t) < 1e-12 ? kInk : kGrey, 1);
    if (std::abs(t) < 1e-12) zero = centres.size();
    texts.push_back(Fixed(t, step < 0.1 ? 3 : step < 1 ? 2 : 1));
    centres.push_back(xx);
    widths.push_back(TextWidth(texts.back(), scale * 0.9));
  }
  for (size_t i : TickLabelsShown(centres, widths, zero, width, 6))
    DrawLabel(img, texts[i], {centres[i] - widths[i] / 2, bottom + line - 4}, scale * 0.9, kInk);
  const int n = static_cast<int>(chart.bars.size());
  const double row = static_cast<double>(bottom - top) / n;
  for (int i = 0; i < n; ++i) {
    const ZernikeChartBar& b = chart.bars[static_cast<size_t>(i)];
    const int y0 = static_cast<int>(top + i * row), y1 = static_cast<int>(top + (i + 1) * row);
    const int cy = (y0 + y1) / 2;
    DrawLabel(img, b.label, {8, cy + static_cast<int>(8 * scale / 0.5)}, scale, kInk);
    if (!std::isfinite(b.value_um)) continue;
    const Rgb c = PaletteColor(Palette::kDiverging, b.value_um >= 0 ? 0.85 : 0.15);
    const int x0 = px(0), x1 = px(b.value_um);
    const int pad = std::max(1, static_cast<int>(row * 0.18));
    if (x1 != x0)
      cv::rectangle(img, cv::Point(std::min(x0, x1), y0 + pad),
                    cv::Point(std::max(x0, x1), y1 - pad), cv::Scalar(c.b, c.g, c.r), cv::FILLED);
    DrawLabel(img, Fixed(b.value_um, 3), {right + 8, cy + static_cast<int>(8 * scale / 0.5)}, scale,
              kInk);
  }
  cv::rectangle(img, cv::Point(left, top), cv::Point(right, bottom), kInk, 1);
}

void WriteZernikeChartPng(const ZernikeChart& chart,
                          int width,
                          int height,
                          const std::filesystem::path& png_path) {
  if (width < 200 || height < 120 || width > 4096 || height > 4096)
    throw InvalidInputError(
        Str("Zernike chart: size ", width, " x ", height, " px outside 200..4096 x 120..4096"));
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawZernikeChart(chart, img, 0, 0, width, height);
  WritePngFile(PixelRows{img.data, img.cols, img.rows, img.step, ChannelOrder::kBgr}, png_path);
}

}  // namespace lensqc::reports
