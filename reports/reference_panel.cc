#include "reports/reference_panel.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "reports/colormap.h"
#include "reports/draw_text.h"
#include "reports/png.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"

namespace lensqc::reports {
namespace {

// Labels say "dS" and "deg"; lengths are in µm (reports/draw_text.h draws the sign).
const cv::Scalar kInk(30, 30, 30);
const cv::Scalar kGrey(150, 150, 150);
const cv::Scalar kLight(225, 225, 225);
const cv::Scalar kWhite(255, 255, 255);
// Sphere in blue, cylinder in orange (colour-blind safe pair).
const cv::Scalar kSphere(180, 100, 30);
const cv::Scalar kCylinder(20, 120, 230);

void Text(cv::Mat& img,
          const std::string& s,
          cv::Point at,
          double scale = 0.45,
          const cv::Scalar& color = kInk,
          int thickness = 1) {
  DrawLabel(img, s, at, scale, color, thickness);
}

int TextWidth(const std::string& s, double scale = 0.45, int thickness = 1) {
  return LabelWidth(s, scale, thickness);
}

// A judged figure in its verdict's colour (reports/colormap.h), one not judged in ink.
cv::Scalar VerdictColour(const std::optional<Verdict>& verdict) {
  if (!verdict || *verdict == Verdict::kError) return kInk;
  const Rgb c = VerdictRgb(*verdict);
  return cv::Scalar(c.b, c.g, c.r);
}

std::string Figure(const JudgedFigure& f, int decimals) {
  std::string s = Fixed(f.value, decimals);
  if (std::isfinite(f.limit)) s += " / " + Fixed(f.limit, decimals);
  return s;
}

Image FromMat(const cv::Mat& bgr, std::vector<TextRun> text = {}) {
  Image out;
  out.text = std::move(text);
  out.width = bgr.cols;
  out.height = bgr.rows;
  out.rgb.resize(static_cast<size_t>(out.width) * out.height * 3);
  cv::Mat rgb(out.height, out.width, CV_8UC3, out.rgb.data());
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return out;
}

void DashedLine(cv::Mat& img,
                cv::Point2d a,
                cv::Point2d b,
                const cv::Scalar& c,
                int thickness,
                double dash = 8) {
  const double len = cv::norm(b - a);
  if (len < 1e-9) return;
  const cv::Point2d d = (b - a) / len;
  for (double s = 0; s < len; s += 2 * dash) {
    const double e = std::min(len, s + dash);
    cv::line(img, a + d * s, a + d * e, c, thickness, cv::LINE_AA);
  }
}

void DashedCircle(cv::Mat& img, cv::Point2d c, double r, const cv::Scalar& colour, int thickness) {
  const int n = std::max(16, static_cast<int>(2 * M_PI * r / 6) & ~1);
  for (int i = 0; i < n; i += 2) {
    const double a0 = 2 * M_PI * i / n, a1 = 2 * M_PI * (i + 1) / n;
    cv::line(img, c + r * cv::Point2d(std::cos(a0), std::sin(a0)),
             c + r * cv::Point2d(std::cos(a1), std::sin(a1)), colour, thickness, cv::LINE_AA);
  }
}

}  // namespace

ImageView View(Image& image) {
  return ImageView{image.rgb.data(), image.width, image.height,
                   static_cast<size_t>(image.width) * 3, false};
}

void WritePng(const Image& image, const std::filesystem::path& path) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() != static_cast<size_t>(image.width) * image.height * 3)
    throw InvalidInputError(path.string() + ": image of inconsistent size");
  WritePngFile(PixelRows{image.rgb.data(), image.width, image.height,
                         static_cast<size_t>(image.width) * 3, ChannelOrder::kRgb},
               path);
}

void MarkReferencePoints(ImageView view, const MapFrame& frame, const std::vector<MapMark>& marks) {
  if (!view.data || view.width <= 0 || view.height <= 0) return;
  cv::Mat img(view.height, view.width, CV_8UC3, view.data, view.row_bytes);
  // The drawing colours are symmetric in R and B (black ink, white halo), so the view's channel
  // order does not matter.
  const cv::Scalar ink(0, 0, 0), halo(255, 255, 255);
  for (const MapMark& m : marks) {
    const Vec2 p = frame.ToPixel(m.xy_mm);
    const cv::Point2d c(p.x(), p.y());
    for (int pass = 0; pass < 2; ++pass) {  // halo first, then ink on top
      const cv::Scalar& colour = pass == 0 ? halo : ink;
      const int t = pass == 0 ? 3 : 1;
      if (m.zone_radius_mm > 0) DashedCircle(img, c, m.zone_radius_mm * frame.px_per_mm, colour, t);
      if (m.point_radius_mm > 0)
        cv::circle(img, c, static_cast<int>(std::lround(m.point_radius_mm * frame.px_per_mm)),
                   colour, t, cv::LINE_AA);
      const double arm = 6;
      cv::line(img, c - cv::Point2d(arm, 0), c + cv::Point2d(arm, 0), colour, t, cv::LINE_AA);
      cv::line(img, c - cv::Point2d(0, arm), c + cv::Point2d(0, arm), colour, t, cv::LINE_AA);
      // The name beside the fit circle, right of it and a little up.
      const double off = std::max(8.0, m.point_radius_mm * frame.px_per_mm + 3);
      const cv::Point label(static_cast<int>(c.x + off), static_cast<int>(c.y - 4));
      DrawLabel(img, m.name, label, 0.45, colour, pass == 0 ? 4 : 1);
    }
  }
}

Image RenderReferenceTable(const ReferenceTable& table, int width_px) {
  if (width_px < 400 || width_px > 4096)
    throw InvalidInputError(Str("reference table width must be 400 to 4096 px, got ", width_px));
  // Body text size or larger (kBodyTextScale): the table decides a progressive's verdict, and a
  // page draws it unscaled across its width (issue 33.5).
  const double head_scale = kBodyTextScale, cell_scale = kBodyTextScale + 0.04;
  const int row_h = 30, top = 40;
  const int rows = static_cast<int>(table.rows.size());
  const int extra = static_cast<int>(table.extra.size());
  const int notes = static_cast<int>(table.notes.size());
  const int note_h = 24;
  const int height = top + row_h * (rows + 1) + 10 + row_h * extra + 8 + note_h * notes + 10;
  cv::Mat img(height, width_px, CV_8UC3, kWhite);
  std::vector<TextRun> text;  // the table's text, for a PDF's text layer (Image::text)
  const TextRecording recording(text, img.data, img.cols, img.rows, img.step);
  Text(img, table.title, {10, 26}, 0.62, kInk, 1);
  // Columns: point, position, mean sphere design/measured, error/limit, cylinder design/measured,
  // error/limit, axis, axis error/limit, points.
  const char* heads[] = {"point",      "x, y mm",      "S design", "S meas.",
                         "dS / tol D", "C design",     "C meas.",  "|dC| / tol D",
                         "axis deg",   "d axis / tol", "n"};
  const double weights[] = {0.6, 1.1, 0.8, 0.8, 1.2, 0.8, 0.8, 1.2, 0.8, 1.2, 0.5};
  double sum = 0;
  for (double w : weights) sum += w;
  std::vector<int> x(12);
  x[0] = 10;
  for (int i = 0; i < 11; ++i)
    x[i + 1] = x[i] + static_cast<int>((width_px - 20) * weights[i] / sum);
  int y = top;
  cv::rectangle(img, cv::Rect(6, y, width_px - 12, row_h), kLight, cv::FILLED);
  for (int i = 0; i < 11; ++i) Text(img, heads[i], {x[i], y + 21}, head_scale);
  y += row_h;
  for (const ReferenceTableRow& r : table.rows) {
    const std::string cells[] = {r.name,
                                 Fixed(r.xy_mm.x(), 1) + ", " + Fixed(r.xy_mm.y(), 1),
                                 Fixed(r.design_mean_sphere_dpt, 2),
                                 Fixed(r.measured_mean_sphere_dpt, 2),
                                 Figure(r.mean_sphere_error_dpt, 3),
                                 Fixed(r.design_cylinder_dpt, 2),
                                 Fixed(r.measured_cylinder_dpt, 2),
                                 Figure(r.cylinder_error_dpt, 3),
                                 r.no_axis ? std::string("\u2014") : Fixed(r.axis_deg, 1),
                                 Figure(r.axis_error_deg, 1),
                                 std::to_string(r.count)};
    const cv::Scalar colours[] = {kInk,
                                  kInk,
                                  kInk,
                                  kInk,
                                  VerdictColour(r.mean_sphere_error_dpt.verdict),
                                  kInk,
                                  kInk,
                                  VerdictColour(r.cylinder_error_dpt.verdict),
                                  kInk,
                                  VerdictColour(r.axis_error_deg.verdict),
                                  kInk};
    for (int i = 0; i < 11; ++i)
      Text(img, cells[i], {x[i], y + 21}, cell_scale, colours[i], colours[i] == kInk ? 1 : 2);
    cv::line(img, {6, y + row_h}, {width_px - 6, y + row_h}, kLight, 1);
    y += row_h;
  }
  y += 10;
  for (const auto& [label, f] : table.extra) {
    Text(img, label, {x[0], y + 21}, cell_scale);
    std::string s = Figure(f, 3);
    if (std::isfinite(f.uncertainty)) s += "  (U " + Fixed(f.uncertainty, 3) + ")";
    if (f.verdict) s += "  " + std::string(ToString(*f.verdict));
    Text(img, s, {std::max(x[3], x[0] + TextWidth(label, cell_scale) + 16), y + 21}, cell_scale,
         VerdictColour(f.verdict), f.verdict ? 2 : 1);
    y += row_h;
  }
  y += 8;
  for (const std::string& n : table.notes) {
    Text(img, n, {x[0], y + 16}, kBodyTextScale, cv::Scalar(90, 90, 90));
    y += note_h;
  }
  return FromMat(img, std::move(text));
}

Image RenderCorridorProfile(const CorridorProfile& profile, int width_px, int height_px) {
  if (width_px < 200 || width_px > 4096 || height_px < 200 || height_px > 4096)
    throw InvalidInputError(
        Str("corridor profile size must be 200 to 4096 px, got ", width_px, " x ", height_px));
  std::vector<CorridorSample> s = profile.samples;
  if (s.size() < 2) throw InvalidInputError("corridor profile needs at least 2 samples");
  std::sort(s.begin(), s.end(), [](const auto& a, const auto& b) { return a.y_mm < b.y_mm; });
  cv::Mat img(height_px, width_px, CV_8UC3, kWhite);
  std::vector<TextRun> text;  // the plot's text, for a PDF's text layer (Image::text)
  const TextRecording recording(text, img.data, img.cols, img.rows, img.step);
  Text(img, profile.title + "  (x = " + Fixed(profile.x_mm, 1) + " mm)", {10, 24}, 0.6);
  const cv::Rect plot(70, 50, width_px - 100, height_px - 130);
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const CorridorSample& c : s)
    for (double v : {c.design_mean_sphere_dpt, c.measured_mean_sphere_dpt, c.design_cylinder_dpt,
                     c.measured_cylinder_dpt})
      if (std::isfinite(v)) lo = std::min(lo, v), hi = std::max(hi, v);
  if (!std::isfinite(lo)) lo = 0, hi = 1;
  lo = std::min(lo, 0.0);
  const double pad = 0.05 * std::max(hi - lo, 0.5);
  lo -= pad, hi += pad;
  const double y0 = s.front().y_mm, y1 = s.back().y_mm;
  auto px = [&](double y_mm, double dpt) {
    return cv::Point2d(plot.x + (y_mm - y0) / std::max(y1 - y0, 1e-9) * plot.width,
                       plot.y + plot.height - (dpt - lo) / (hi - lo) * plot.height);
  };
  // Grid and ticks: 0.5 D (or 1 D) horizontally, 5 mm vertically.
  const double step_d = hi - lo > 4 ? 1.0 : 0.5;
  for (double d = std::ceil(lo / step_d) * step_d; d <= hi; d += step_d) {
    const cv::Point2d a = px(y0, d), b = px(y1, d);
    cv::line(img, a, b, kLight, 1);
    Text(img, Fixed(std::abs(d) < 1e-9 ? 0.0 : d, 1), {plot.x - 40, static_cast<int>(a.y) + 5}, 0.4,
         kGrey);
  }
  for (double y = std::ceil(y0 / 5) * 5; y <= y1; y += 5) {
    const cv::Point2d a = px(y, lo), b = px(y, hi);
    cv::line(img, a, b, kLight, 1);
    Text(img, Fixed(y, 0), {static_cast<int>(a.x) - 8, plot.y + plot.height + 18}, 0.4, kGrey);
  }
  cv::rectangle(img, plot, kGrey, 1);
  Text(img, "y (mm), top of the lens to the right",
       {plot.x + plot.width / 2 - 120, plot.y + plot.height + 38}, 0.42, kGrey);
  Text(img, "D", {20, plot.y + plot.height / 2}, 0.5, kGrey);
  // Reference points.
  auto vline = [&](double y, const std::string& label) {
    if (!std::isfinite(y) || y < y0 || y > y1) return;
    DashedLine(img, px(y, lo), px(y, hi), kInk, 1, 5);
    Text(img, label, {static_cast<int>(px(y, hi).x) + 4, plot.y + 14}, 0.42);
  };
  vline(profile.drp_y_mm, "DRP");
  vline(profile.nrp_y_mm, "NRP");
  vline(profile.fc_y_mm, "FC");
  // Curves: design solid, measured dashed; gaps at NaN.
  auto curve = [&](double CorridorSample::*field, const cv::Scalar& colour, bool dashed) {
    for (size_t i = 1; i < s.size(); ++i) {
      const double a = s[i - 1].*field, b = s[i].*field;
      if (!std::isfinite(a) || !std::isfinite(b)) continue;
      if (dashed && i % 2) continue;  // every other segment: a dashed line at the sample step
      cv::line(img, px(s[i - 1].y_mm, a), px(s[i].y_mm, b), colour, 2, cv::LINE_AA);
    }
  };
  curve(&CorridorSample::design_mean_sphere_dpt, kSphere, false);
  curve(&CorridorSample::measured_mean_sphere_dpt, kSphere, true);
  curve(&CorridorSample::design_cylinder_dpt, kCylinder, false);
  curve(&CorridorSample::measured_cylinder_dpt, kCylinder, true);
  // The addition: a bracket at the NRP from the DRP's design mean sphere to the NRP's.
  auto design_at = [&](double y) {
    double best = std::numeric_limits<double>::quiet_NaN(), d = 1e9;
    for (const CorridorSample& c : s)
      if (std::abs(c.y_mm - y) < d) d = std::abs(c.y_mm - y), best = c.design_mean_sphere_dpt;
    return best;
  };
  if (std::isfinite(profile.drp_y_mm) && std::isfinite(profile.nrp_y_mm)) {
    const double sd = design_at(profile.drp_y_mm), sn = design_at(profile.nrp_y_mm);
    if (std::isfinite(sd) && std::isfinite(sn)) {
      const double xb = std::clamp(profile.nrp_y_mm - 2.0, y0, y1);
      DashedLine(img, px(xb, sd), px(profile.drp_y_mm, sd), kSphere, 1, 4);
      cv::line(img, px(xb, sd), px(xb, sn), kInk, 2, cv::LINE_AA);
      cv::line(img, px(xb, sd) - cv::Point2d(5, 0), px(xb, sd) + cv::Point2d(5, 0), kInk, 2);
      cv::line(img, px(xb, sn) - cv::Point2d(5, 0), px(xb, sn) + cv::Point2d(5, 0), kInk, 2);
      std::string label = "add " + Fixed(profile.design_addition_dpt, 2) + " D";
      if (std::isfinite(profile.measured_addition_dpt))
        label += ", measured " + Fixed(profile.measured_addition_dpt, 2) + " D";
      // Under the distance level, clear of the curves of a rising add.
      const cv::Point2d foot = px(xb, std::min(sd, sn));
      Text(img, label, {static_cast<int>(foot.x) + 10, static_cast<int>(foot.y) + 22}, 0.45, kInk,
           1);
    }
  }
  // Legend.
  const int ly = height_px - 12;
  int lx = plot.x;
  auto legend = [&](const std::string& label, const cv::Scalar& colour, bool dashed) {
    if (dashed) {
      cv::line(img, {lx, ly - 4}, {lx + 10, ly - 4}, colour, 2);
      cv::line(img, {lx + 18, ly - 4}, {lx + 28, ly - 4}, colour, 2);
    } else {
      cv::line(img, {lx, ly - 4}, {lx + 28, ly - 4}, colour, 2);
    }
    Text(img, label, {lx + 34, ly}, 0.42);
    lx += 44 + TextWidth(label, 0.42);
  };
  legend("mean sphere, design", kSphere, false);
  legend("measured", kSphere, true);
  legend("cylinder, design", kCylinder, false);
  legend("measured", kCylinder, true);
  return FromMat(img, std::move(text));
}

}  // namespace lensqc::reports
