// Text on the report images (reports/ only). OpenCV's Hershey font draws ASCII only; lensqc's
// labels need three more signs, drawn here as strokes of their own: "µ" (U+00B5, as in µm) as a
// 'u' with a descender on its left stem, "°" (U+00B0) as a small ring, "²" (U+00B2, as in mm²)
// as a small raised '2', "—" (U+2014, an em dash: nothing there) as a dash an 'M' wide. Any other
// character outside ASCII is drawn as '?'.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>  // the Hershey font names
#include <string>
#include <string_view>
#include <vector>

#include "reports/png.h"  // TextRun

namespace lensqc::reports {

inline constexpr int kReportFont = cv::FONT_HERSHEY_SIMPLEX;

// Draws `text` with its baseline's left end at `at`.
void DrawLabel(cv::Mat& img, std::string_view text, cv::Point at, double scale,
              const cv::Scalar& colour, int thickness = 1);

// While one is alive on a thread, DrawLabel on that thread records each text it draws into
// `runs` when it draws into the `width` x `height` image of 3-byte pixels at `data` (`row_bytes`
// apart), or into a view of part of it (a cell): positions in that image's pixels. Text drawn
// into other images (a scratch picture scaled later) is not recorded, as its place on the page is
// not known. One recording a thread at a time; a nested one replaces the outer until it ends.
class TextRecording {
 public:
  TextRecording(std::vector<TextRun>& runs, const uint8_t* data, int width, int height,
                size_t row_bytes);
  ~TextRecording();
  TextRecording(const TextRecording&) = delete;
  TextRecording& operator=(const TextRecording&) = delete;

  // The run of `text` drawn at `at` into `img`, if `img` lies in the recorded image.
  void Record(const cv::Mat& img, std::string_view text, cv::Point at, double scale,
              int thickness);
  // A run placed in `img`'s pixels (a picture's text where the picture was copied), likewise.
  void Place(const cv::Mat& img, TextRun run);

 private:
  std::vector<TextRun>& runs_;
  const uint8_t* data_;
  int width_, height_;
  size_t row_bytes_;
  TextRecording* outer_;
};

// The thread's TextRecording's Place for each run; nothing when none is alive.
void RecordPlacedText(const cv::Mat& img, const std::vector<TextRun>& runs);

// Width in pixels that DrawLabel takes for `text`.
int LabelWidth(std::string_view text, double scale, int thickness = 1);

// `text` broken into lines that each take at most `max_width_px` (LabelWidth): at spaces where it
// can, inside a word only where that word alone is wider, never inside a character. A text that
// fits is its one line, unchanged; otherwise nothing is left out: the lines joined with spaces
// give the text back (a run of spaces as one). An empty text gives one empty line.
std::vector<std::string> WrapLabel(std::string_view text,
                                   int max_width_px,
                                   double scale,
                                   int thickness = 1);

// The largest scale, at most `scale` and at least `min_scale`, at which `text` takes at most
// `max_width_px`; `min_scale` where even that is too wide (the caller wraps then).
double FitLabelScale(
    std::string_view text, int max_width_px, double scale, double min_scale, int thickness = 1);

}  // namespace lensqc::reports
