#include "reports/draw_text.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <string>

namespace lensqc::reports {
namespace {

enum class Piece { kAscii, kMicro, kDegree, kSquared, kEmDash };

// The size of the raised '2' of "²" against the text's scale.
constexpr double kSuperscript = 0.6;

// Calls `f(piece, ascii_text)` for the runs of `text`: ASCII text, or one special sign.
template <typename F>
void ForEachPiece(std::string_view text, F&& f) {
  std::string run;
  for (size_t i = 0; i < text.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(text[i]);
    if (c < 0x80) {
      run += static_cast<char>(c);
      continue;
    }
    if (!run.empty()) f(Piece::kAscii, run), run.clear();
    if (c == 0xC2 && i + 1 < text.size() &&
        (text[i + 1] == '\xB5' || text[i + 1] == '\xB0' || text[i + 1] == '\xB2')) {
      f(text[i + 1] == '\xB5'   ? Piece::kMicro
        : text[i + 1] == '\xB0' ? Piece::kDegree
                                : Piece::kSquared,
        std::string());
      ++i;
      continue;
    }
    if (text.substr(i, 3) == "\u2014") {
      f(Piece::kEmDash, std::string());
      i += 2;
      continue;
    }
    // The rest of a multi-byte character is skipped; the character shows as one '?'.
    while (i + 1 < text.size() && (static_cast<unsigned char>(text[i + 1]) & 0xC0) == 0x80) ++i;
    run += '?';
  }
  if (!run.empty()) f(Piece::kAscii, run);
}

cv::Size Extent(const std::string& s, double scale, int thickness) {
  int baseline = 0;
  return cv::getTextSize(s, kReportFont, scale, thickness, &baseline);
}

int PieceWidth(Piece piece, const std::string& ascii, double scale, int thickness) {
  switch (piece) {
    case Piece::kAscii: return Extent(ascii, scale, thickness).width;
    case Piece::kMicro: return Extent("u", scale, thickness).width;
    case Piece::kDegree: return Extent("o", scale, thickness).width * 2 / 3;
    case Piece::kSquared:
      return Extent("2", kSuperscript * scale, thickness).width + 1;
    case Piece::kEmDash: return Extent("M", scale, thickness).width;
  }
  return 0;
}

thread_local TextRecording* recording = nullptr;

// Helvetica's cap height, em (its AFM's CapHeight 718): the PDF text layer's font size is the
// drawn capital's height over it.
constexpr double kHelveticaCapHeight = 0.718;

}  // namespace

TextRecording::TextRecording(std::vector<TextRun>& runs, const uint8_t* data, int width,
                             int height, size_t row_bytes)
    : runs_(runs), data_(data), width_(width), height_(height), row_bytes_(row_bytes),
      outer_(recording) {
  recording = this;
}

TextRecording::~TextRecording() { recording = outer_; }

void TextRecording::Place(const cv::Mat& img, TextRun run) {
  if (run.text.empty() || img.type() != CV_8UC3) return;
  // Where `img` starts in the recorded image: from its pointer, as a cell may be a cv::Mat of
  // its own over the page's pixels (an ImageView wrapped again).
  const uint8_t* start = img.data;
  const size_t bytes = row_bytes_ * static_cast<size_t>(height_);
  if (start < data_ || start >= data_ + bytes) return;
  const size_t offset = static_cast<size_t>(start - data_);
  const int x0 = static_cast<int>(offset % row_bytes_ / 3);
  const int y0 = static_cast<int>(offset / row_bytes_);
  if (x0 + img.cols > width_ || y0 + img.rows > height_) return;
  run.x += static_cast<float>(x0);
  run.y += static_cast<float>(y0);
  runs_.push_back(std::move(run));
}

void TextRecording::Record(const cv::Mat& img, std::string_view text, cv::Point at, double scale,
                           int thickness) {
  const double cap = Extent("H", scale, thickness).height;
  Place(img, TextRun{std::string(text), static_cast<float>(at.x), static_cast<float>(at.y),
                     static_cast<float>(cap / kHelveticaCapHeight),
                     static_cast<float>(LabelWidth(text, scale, thickness))});
}

void RecordPlacedText(const cv::Mat& img, const std::vector<TextRun>& runs) {
  if (recording)
    for (const TextRun& run : runs) recording->Place(img, run);
}

void DrawLabel(cv::Mat& img, std::string_view text, cv::Point at, double scale,
              const cv::Scalar& colour, int thickness) {
  if (recording) recording->Record(img, text, at, scale, thickness);
  int x = at.x;
  ForEachPiece(text, [&](Piece piece, const std::string& ascii) {
    const int width = PieceWidth(piece, ascii, scale, thickness);
    if (piece == Piece::kAscii) {
      cv::putText(img, ascii, {x, at.y}, kReportFont, scale, colour, thickness, cv::LINE_AA);
    } else if (piece == Piece::kMicro) {
      // A 'u' whose left stem runs on below the baseline.
      cv::putText(img, "u", {x, at.y}, kReportFont, scale, colour, thickness, cv::LINE_AA);
      const cv::Size u = Extent("u", scale, thickness);
      const int stem_x = x + std::max(1, static_cast<int>(std::lround(0.22 * u.width)));
      cv::line(img, {stem_x, at.y - u.height / 2}, {stem_x, at.y + u.height / 2}, colour,
               thickness, cv::LINE_AA);
    } else if (piece == Piece::kSquared) {
      const int cap = Extent("H", scale, thickness).height;
      cv::putText(img, "2", {x, at.y - (cap * 9) / 20}, kReportFont, kSuperscript * scale, colour,
                  thickness, cv::LINE_AA);
    } else if (piece == Piece::kEmDash) {
      // A line at half an 'x' high, a stroke's width in from each end.
      const int y = at.y - Extent("x", scale, thickness).height / 2;
      cv::line(img, {x + thickness, y}, {x + width - 1 - thickness, y}, colour, thickness,
               cv::LINE_AA);
    } else {
      const int cap = Extent("H", scale, thickness).height;
      const int r = std::max(1, static_cast<int>(std::lround(0.18 * cap)));
      cv::circle(img, {x + r + 1, at.y - cap + r}, r, colour, thickness, cv::LINE_AA);
    }
    x += width;
  });
}

int LabelWidth(std::string_view text, double scale, int thickness) {
  int width = 0;
  ForEachPiece(text, [&](Piece piece, const std::string& ascii) {
    width += PieceWidth(piece, ascii, scale, thickness);
  });
  return width;
}

std::vector<std::string> WrapLabel(std::string_view text,
                                   int max_width_px,
                                   double scale,
                                   int thickness) {
  auto fits = [&](const std::string& s) { return LabelWidth(s, scale, thickness) <= max_width_px; };
  if (fits(std::string(text))) return {std::string(text)};
  std::vector<std::string> lines;
  std::string line;
  size_t i = 0;
  while (i < text.size()) {
    if (text[i] == ' ') {
      ++i;
      continue;
    }
    const size_t end = std::min(text.find(' ', i), text.size());
    const std::string word(text.substr(i, end - i));
    i = end;
    if (fits(line.empty() ? word : line + " " + word)) {
      line = line.empty() ? word : line + " " + word;
      continue;
    }
    if (!line.empty()) lines.push_back(line), line.clear();
    // A word wider than a line is broken between characters (a UTF-8 sequence stays whole), at
    // least one character a line.
    for (size_t k = 0; k < word.size();) {
      size_t next = k + 1;
      while (next < word.size() && (static_cast<unsigned char>(word[next]) & 0xC0) == 0x80) ++next;
      const std::string character = word.substr(k, next - k);
      if (!line.empty() && !fits(line + character)) lines.push_back(line), line.clear();
      line += character;
      k = next;
    }
  }
  if (!line.empty() || lines.empty()) lines.push_back(line);
  return lines;
}

double FitLabelScale(
    std::string_view text, int max_width_px, double scale, double min_scale, int thickness) {
  const int width = LabelWidth(text, scale, thickness);
  if (width <= max_width_px || width <= 0) return scale;
  // Hershey text width is close to proportional to the scale; step down until it fits.
  double s = std::max(min_scale, scale * max_width_px / width);
  while (s > min_scale && LabelWidth(text, s, thickness) > max_width_px)
    s = std::max(min_scale, s - 0.01);
  return s;
}

}  // namespace lensqc::reports
