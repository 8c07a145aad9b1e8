#include "reports/trend_charts.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "reports/colormap.h"
#include "reports/draw_text.h"
#include "reports/png.h"

namespace lensqc::reports {
namespace {

const cv::Scalar kInk(30, 30, 30);
const cv::Scalar kGrid(225, 225, 225);
const cv::Scalar kPoint(150, 90, 40);      // BGR: a dark steel blue
const cv::Scalar kBreak(40, 40, 220);      // red: a point that breaks a rule
const cv::Scalar kCentre(60, 140, 40);     // green centre line
const cv::Scalar kLimit(40, 40, 200);      // red control limits (dashed)
const cv::Scalar kTolerance(0, 120, 230);  // orange tolerance
const cv::Scalar kPass(80, 160, 60), kIndeterminate(0, 175, 240), kFail(50, 50, 210),
    kError(150, 150, 150);

std::string Fmt(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%.4g", v);
  return text;
}

// The least of 1, 2, 2.5, 5 or 10 times a power of ten that is >= v.
double NiceAbove(double v) {
  if (!(v > 0)) return 1.0;
  const double p = std::pow(10.0, std::floor(std::log10(v)));
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0})
    if (m * p >= v * (1 - 1e-12)) return m * p;
  return 10 * p;
}

int TextWidth(const std::string& s, double scale) {
  return LabelWidth(s, scale);
}

void Text(cv::Mat& img,
          const std::string& s,
          int x,
          int y,
          double scale,
          const cv::Scalar& colour = kInk) {
  DrawLabel(img, s, {x, y}, scale, colour);
}

void DashedHorizontal(cv::Mat& img, int x0, int x1, int y, const cv::Scalar& colour) {
  for (int x = x0; x < x1; x += 10) cv::line(img, {x, y}, {std::min(x + 6, x1), y}, colour, 1);
}

// A plot area with a value axis; x by point index (centred in equal slots).
struct Panel {
  cv::Rect area;
  double lo = 0, hi = 1;
  size_t slots = 1;

  int X(double i) const {
    return area.x + static_cast<int>(std::lround((i + 0.5) * area.width / slots));
  }
  int Y(double v) const {
    const double t = (v - lo) / (hi - lo);
    return area.y + area.height - static_cast<int>(std::lround(t * area.height));
  }
  bool Inside(double v) const { return v >= lo && v <= hi; }
};

// Grid lines and value labels at nice steps, and the frame.
void DrawValueAxis(cv::Mat& img, const Panel& p, const std::string& unit, double scale) {
  for (double t : NiceTicks({p.lo, p.hi}, 5)) {
    if (!p.Inside(t)) continue;
    const int y = p.Y(t);
    cv::line(img, {p.area.x, y}, {p.area.x + p.area.width, y}, kGrid, 1);
    const std::string label = Fmt(t);
    Text(img, label, p.area.x - TextWidth(label, scale) - 6, y + 4, scale);
  }
  cv::rectangle(img, p.area, kInk, 1);
  if (!unit.empty()) Text(img, unit, p.area.x - TextWidth(unit, scale) - 6, p.area.y - 12, scale);
}

// A horizontal line across the panel with its label right of it.
// Horizontal lines across a panel, each labelled right of the panel; labels of lines that lie
// close together are moved apart so that they never overlap (the lines stay where they are).
struct PanelLine {
  double value;
  std::string label;
  cv::Scalar colour;
  bool dashed;
  int thickness;
};

void DrawLines(cv::Mat& img, const Panel& p, std::vector<PanelLine> lines, double scale) {
  std::vector<std::pair<int, const PanelLine*>> labels;
  for (const PanelLine& l : lines) {
    if (!std::isfinite(l.value) || !p.Inside(l.value)) continue;
    const int y = p.Y(l.value);
    if (l.dashed)
      DashedHorizontal(img, p.area.x, p.area.x + p.area.width, y, l.colour);
    else
      cv::line(img, {p.area.x, y}, {p.area.x + p.area.width, y}, l.colour, l.thickness);
    labels.emplace_back(y, &l);
  }
  std::sort(labels.begin(), labels.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  const int spacing = static_cast<int>(std::lround(30 * scale));
  for (size_t i = 1; i < labels.size(); ++i)
    labels[i].first = std::max(labels[i].first, labels[i - 1].first + spacing);
  for (const auto& [y, l] : labels)
    Text(img, l->label, p.area.x + p.area.width + 6, y + 4, scale, l->colour);
}

// The value range of the I chart: the points and control limits, and the tolerance where it is
// not so far off that the points would be squeezed into a line (it is named at the edge then).
Panel IndividualsRange(const ControlChartPlot& plot, cv::Rect area, std::string& off_scale) {
  const spc::IndividualsChart& c = plot.chart;
  double lo = *std::min_element(c.values.begin(), c.values.end());
  double hi = *std::max_element(c.values.begin(), c.values.end());
  for (double v : {c.ucl, c.lcl})
    if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
  // Equal values give limits a few ulps from them (the mean of equal numbers is not always the
  // number): such a span is none, and the scale is the values' own magnitude.
  const auto negligible = [](double lo_v, double hi_v) {
    return !(hi_v - lo_v > 1e-9 * std::max(std::abs(lo_v), std::abs(hi_v)));
  };
  double span = hi - lo;
  if (negligible(lo, hi)) span = std::max(std::abs(hi) * 0.1, 1e-6);
  for (const auto& [limit, name] : {std::pair{plot.usl, "USL"}, std::pair{plot.lsl, "LSL"}}) {
    if (!std::isfinite(limit)) continue;
    if (limit >= lo - 3 * span && limit <= hi + 3 * span) {
      lo = std::min(lo, limit);
      hi = std::max(hi, limit);
    } else {
      off_scale += Str(off_scale.empty() ? "" : ", ", name, " ", Fmt(limit),
                       limit > hi ? " (above the scale)" : " (below the scale)");
    }
  }
  span = hi - lo;
  if (negligible(lo, hi)) span = std::max(std::abs(hi) * 0.1, 1e-6);
  return Panel{area, lo - 0.06 * span, hi + 0.06 * span, c.values.size()};
}

void DrawIndividuals(cv::Mat& img, const ControlChartPlot& plot, const Panel& p, double scale) {
  const spc::IndividualsChart& c = plot.chart;
  DrawValueAxis(img, p, plot.unit, scale);
  DrawLines(img, p,
            {{plot.usl, "USL " + Fmt(plot.usl), kTolerance, false, 2},
             {plot.lsl, "LSL " + Fmt(plot.lsl), kTolerance, false, 2},
             {c.ucl, "UCL " + Fmt(c.ucl), kLimit, true, 1},
             {c.lcl, "LCL " + Fmt(c.lcl), kLimit, true, 1},
             {c.centre, "CL " + Fmt(c.centre), kCentre, false, 1}},
            scale);
  for (size_t i = 1; i < c.values.size(); ++i)
    cv::line(img, {p.X(i - 1.0), p.Y(c.values[i - 1])},
             {p.X(static_cast<double>(i)), p.Y(c.values[i])}, kPoint, 1, cv::LINE_AA);
  for (size_t i = 0; i < c.values.size(); ++i) {
    const cv::Point at(p.X(static_cast<double>(i)), p.Y(c.values[i]));
    if (c.beyond_limits[i] || c.run_of_eight[i])
      cv::circle(img, at, 5, kBreak, cv::FILLED, cv::LINE_AA);
    else
      cv::circle(img, at, 3, kPoint, cv::FILLED, cv::LINE_AA);
  }
}

void DrawMovingRange(cv::Mat& img, const ControlChartPlot& plot, cv::Rect area, double scale) {
  const spc::IndividualsChart& c = plot.chart;
  double hi = c.mr_ucl;
  for (double v : c.moving_ranges) hi = std::max(hi, v);
  if (!(hi > 0)) hi = 1;
  const Panel p{area, 0, hi * 1.08, c.values.size()};
  DrawValueAxis(img, p, "MR", scale);
  DrawLines(img, p,
            {{c.mr_ucl, "UCL " + Fmt(c.mr_ucl), kLimit, true, 1},
             {c.mr_bar, "MR " + Fmt(c.mr_bar), kCentre, false, 1}},
            scale);
  for (size_t i = 1; i < c.moving_ranges.size(); ++i)
    cv::line(img, {p.X(static_cast<double>(i)), p.Y(c.moving_ranges[i - 1])},
             {p.X(i + 1.0), p.Y(c.moving_ranges[i])}, kPoint, 1, cv::LINE_AA);
  for (size_t i = 0; i < c.moving_ranges.size(); ++i) {
    const cv::Point at(p.X(i + 1.0), p.Y(c.moving_ranges[i]));
    if (c.mr_beyond_limit[i])
      cv::circle(img, at, 5, kBreak, cv::FILLED, cv::LINE_AA);
    else
      cv::circle(img, at, 2, kPoint, cv::FILLED, cv::LINE_AA);
  }
  const std::string note = ChartNote(c);
  if (!note.empty()) Text(img, note, area.x + 10, area.y + 20, scale);
}

}  // namespace

std::string ChartNote(const spc::IndividualsChart& c) {
  if (c.values.size() < 2)
    return "one lens: no moving range and no control limits (they need two lenses or more)";
  if (c.mr_bar == 0)
    return "every value equal: moving range 0, the control limits are the centre line";
  return "";
}

namespace {

void RequireSize(int width, int height, int min_w, int min_h, const char* what) {
  if (width < min_w || height < min_h || width > 4096 || height > 4096)
    throw InvalidInputError(Str(what, ": size ", width, " x ", height, " px outside ", min_w,
                                "..4096 x ", min_h, "..4096"));
}

// Through libpng (reports/png.h), written atomically.
void WriteChartPng(const cv::Mat& img, const std::filesystem::path& png_path) {
  WritePngFile(PixelRows{img.data, img.cols, img.rows, img.step, ChannelOrder::kBgr}, png_path);
}

}  // namespace

std::vector<ChartPointPx> WriteControlChartPng(const ControlChartPlot& plot,
                                               int width,
                                               int height,
                                               const std::filesystem::path& png_path) {
  RequireSize(width, height, 400, 300, "control chart");
  const spc::IndividualsChart& c = plot.chart;
  if (c.values.empty()) throw InvalidInputError("control chart: no points");
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const double scale = std::clamp(width / 2000.0, 0.38, 0.55);
  Text(img, plot.title, 10, 24, scale * 1.15);
  size_t beyond = 0, runs = 0, mr_beyond = 0;
  for (size_t i = 0; i < c.values.size(); ++i) {
    beyond += c.beyond_limits[i] ? 1 : 0;
    runs += c.run_of_eight[i] ? 1 : 0;
  }
  for (bool b : c.mr_beyond_limit) mr_beyond += b ? 1 : 0;
  Text(img,
       Str("n ", c.values.size(), "    rule breaks (red): beyond 3 sigma ", beyond,
           ", 8th+ in a row on one side ", runs, ", moving range above its UCL ", mr_beyond),
       10, 46, scale, beyond + runs + mr_beyond ? kBreak : kInk);
  const int left = 70, right = width - 110, top = 72, bottom = height - 44;
  const int i_height = static_cast<int>((bottom - top) * 0.62);
  const cv::Rect i_area(left, top, right - left, i_height);
  const cv::Rect mr_area(left, top + i_height + 30, right - left, bottom - top - i_height - 30);
  std::string off_scale;
  const Panel p = IndividualsRange(plot, i_area, off_scale);
  DrawIndividuals(img, plot, p, scale);
  if (!off_scale.empty()) {
    const std::string note = "tolerance " + off_scale;
    Text(img, note, right - TextWidth(note, scale), top - 8, scale, kTolerance);
  }
  DrawMovingRange(img, plot, mr_area, scale);
  // The x axis: the lens number in check order, with the first and last days.
  const int y = bottom + 16;
  const std::string axis = "lens, in check order";
  const int axis_x = left + (right - left - TextWidth(axis, scale)) / 2;
  Text(img, axis, axis_x, y, scale);
  // The first and last lens numbers, where they leave the caption free (one lens's point lies
  // under it).
  const std::string last = Str(c.values.size());
  for (const auto& [label, at] : {std::pair<std::string, int>{"1", p.X(0) - 3},
                                  {last, p.X(c.values.size() - 1.0) - TextWidth(last, scale) / 2}}) {
    const int w = TextWidth(label, scale);
    if ((at + w < axis_x - 6 || at > axis_x + TextWidth(axis, scale) + 6) &&
        (label == "1" || c.values.size() > 1))
      Text(img, label, at, y, scale);
  }
  if (!plot.first_label.empty()) Text(img, plot.first_label, left, y + 18, scale);
  if (!plot.last_label.empty())
    Text(img, plot.last_label, right - TextWidth(plot.last_label, scale), y + 18, scale);
  WriteChartPng(img, png_path);
  std::vector<ChartPointPx> points;
  for (size_t i = 0; i < c.values.size(); ++i)
    points.push_back({p.X(static_cast<double>(i)), p.Y(c.values[i])});
  return points;
}

namespace {

void DrawDays(cv::Mat& img, const YieldChart& chart, cv::Rect area, double scale) {
  size_t most = 1;
  for (const YieldBar& d : chart.days)
    most = std::max(most, d.pass + d.indeterminate + d.fail + d.error);
  const double top_count = NiceAbove(static_cast<double>(most));
  const Panel p{area, 0, top_count, std::max<size_t>(1, chart.days.size())};
  DrawValueAxis(img, p, "lenses", scale);
  const double slot = static_cast<double>(area.width) / p.slots;
  const int half = std::clamp(static_cast<int>(slot * 0.35), 1, 40);
  std::vector<cv::Point> yield_line;
  for (size_t i = 0; i < chart.days.size(); ++i) {
    const YieldBar& d = chart.days[i];
    const int x = p.X(static_cast<double>(i));
    double base = 0;
    for (const auto& [count, colour] :
         {std::pair{d.pass, kPass}, std::pair{d.indeterminate, kIndeterminate},
          std::pair{d.fail, kFail}, std::pair{d.error, kError}}) {
      if (!count) continue;
      cv::rectangle(img, cv::Point(x - half, p.Y(base + count)), cv::Point(x + half, p.Y(base)),
                    colour, cv::FILLED);
      base += count;
    }
    const size_t total = d.pass + d.indeterminate + d.fail + d.error;
    if (total)
      yield_line.emplace_back(
          x, area.y + area.height -
                 static_cast<int>(std::lround(area.height * d.pass / double(total))));
  }
  // The yield on its own 0..100 % axis at the right.
  for (int pct = 0; pct <= 100; pct += 25) {
    const int y = area.y + area.height - area.height * pct / 100;
    Text(img, Str(pct, "%"), area.x + area.width + 6, y + 4, scale);
  }
  Text(img, "yield", area.x + area.width + 6, area.y - 12, scale);
  for (size_t i = 1; i < yield_line.size(); ++i)
    cv::line(img, yield_line[i - 1], yield_line[i], kInk, 2, cv::LINE_AA);
  for (const cv::Point& pt : yield_line) cv::circle(img, pt, 4, kInk, cv::FILLED, cv::LINE_AA);
  // Day labels: as many as fit, evenly spaced.
  const int label_w = TextWidth("2026-12-15", scale) + 12;
  const size_t every = std::max<size_t>(1, static_cast<size_t>(std::ceil(label_w / slot)));
  for (size_t i = 0; i < chart.days.size(); i += every) {
    const std::string& label = chart.days[i].label;
    Text(img, label, p.X(static_cast<double>(i)) - TextWidth(label, scale) / 2,
         area.y + area.height + 16, scale);
  }
}

void DrawReasons(cv::Mat& img, const YieldChart& chart, cv::Rect area, double scale) {
  Text(img, "Reasons of the lenses that did not pass (lenses; a lens may have several)", area.x,
       area.y - 8, scale * 1.05);
  if (chart.reasons.empty()) {
    Text(img, "none: every lens passed", area.x + 10, area.y + 24, scale);
    return;
  }
  const size_t shown = std::min<size_t>(chart.reasons.size(), 8);
  size_t most = 1;
  for (size_t i = 0; i < shown; ++i) most = std::max(most, chart.reasons[i].lenses);
  const int label_w = std::min(area.width / 2, 8 + TextWidth(std::string(56, 'n'), scale));
  const int bar_x = area.x + label_w, bar_w = area.width - label_w - 50;
  const double row = std::min(34.0, static_cast<double>(area.height) / shown);
  for (size_t i = 0; i < shown; ++i) {
    const ReasonBar& r = chart.reasons[i];
    const int y0 = area.y + static_cast<int>(i * row),
              y1 = area.y + static_cast<int>((i + 1) * row);
    std::string label = std::string(ToString(r.verdict)) + ": " + r.label;
    while (label.size() > 4 && TextWidth(label, scale) > label_w - 10)
      label.resize(label.size() - 4), label += "...";
    const int cy = (y0 + y1) / 2 + 4;
    Text(img, label, area.x, cy, scale);
    const cv::Scalar colour = r.verdict == Verdict::kFail    ? kFail
                              : r.verdict == Verdict::kError ? kError
                                                             : kIndeterminate;
    const int w = std::max(1, static_cast<int>(std::lround(bar_w * r.lenses / double(most))));
    const int pad = std::max(2, static_cast<int>(row * 0.2));
    cv::rectangle(img, cv::Point(bar_x, y0 + pad), cv::Point(bar_x + w, y1 - pad), colour,
                  cv::FILLED);
    Text(img, Str(r.lenses), bar_x + w + 6, cy, scale);
  }
  if (chart.reasons.size() > shown)
    Text(img, Str("and ", chart.reasons.size() - shown, " more in trend.html"), area.x,
         area.y + area.height + 16, scale);
}

}  // namespace

void WriteYieldChartPng(const YieldChart& chart,
                        int width,
                        int height,
                        const std::filesystem::path& png_path) {
  RequireSize(width, height, 400, 300, "yield chart");
  if (chart.days.empty()) throw InvalidInputError("yield chart: no days");
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const double scale = std::clamp(width / 2000.0, 0.38, 0.55);
  Text(img, chart.title, 10, 24, scale * 1.15);
  // The legend.
  int x = 10;
  for (const auto& [name, colour] :
       {std::pair{"pass", kPass}, std::pair{"indeterminate", kIndeterminate},
        std::pair{"fail", kFail}, std::pair{"error", kError},
        std::pair{"yield (pass share)", kInk}}) {
    cv::rectangle(img, cv::Rect(x, 36, 12, 12), colour, cv::FILLED);
    Text(img, name, x + 16, 47, scale);
    x += 16 + TextWidth(name, scale) + 18;
  }
  const int left = 70, right = width - 60, top = 84;
  const int days_h = static_cast<int>((height - top) * 0.5);
  DrawDays(img, chart, cv::Rect(left, top, right - left, days_h), scale);
  const int reasons_top = top + days_h + 56;
  DrawReasons(img, chart, cv::Rect(10, reasons_top, width - 20, height - reasons_top - 24), scale);
  WriteChartPng(img, png_path);
}

}  // namespace lensqc::reports
