// PNG files of 8-bit colour images, written with zlib and read with libpng. OpenCV's imgcodecs is
// not used: Debian builds it against GDAL, GDCM, poppler, HDF5 and more, which put about 130 extra shared
// libraries into every lensqc process (a fifth of a second of start-up spent in the dynamic
// loader) for the one format lensqc writes.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace lensqc::reports {

// The order of the three bytes of a pixel in memory (OpenCV's drawing works in BGR).
enum class ChannelOrder { kRgb, kBgr };

// A line of text as drawn on an image (reports/draw_text.h's DrawLabel records them while a
// TextRecording is active), for a PDF's text layer: the UTF-8 text, its baseline's left end and
// its drawn width in the image's pixels, and the font size (em) in pixels.
struct TextRun {
  std::string text;
  float x = 0, y = 0;  // baseline's left end, pixels from the image's top left
  float size = 0;      // em, pixels
  float width = 0;     // as drawn, pixels
};

// Pixel rows in memory: `height` rows of `width` three-byte pixels, `stride_bytes` apart.
struct PixelRows {
  const uint8_t* data = nullptr;
  int width = 0;            // pixels, > 0
  int height = 0;           // pixels, > 0
  size_t stride_bytes = 0;  // from one row's start to the next, >= 3 * width
  ChannelOrder order = ChannelOrder::kRgb;
  const std::vector<TextRun>* text = nullptr;  // the text drawn on the pixels (none: nullptr)
};

// The text runs as the bytes of a PNG chunk and back: one run a line, "x y size width" (pixels,
// one decimal) and a tab before the text (tabs and line breaks in it become spaces). Parsing
// skips a malformed line.
std::string SerializeTextRuns(const std::vector<TextRun>& runs);
std::vector<TextRun> ParseTextRuns(std::string_view bytes);

// The type of the private, ancillary PNG chunk that carries the text runs ("lqTX": not safe to
// copy, as the positions are the pixels'), for EncodePdfOfPng's text layer.
inline constexpr char kTextRunChunk[5] = "lqTX";

// The PNG file's bytes (8-bit RGB, no alpha): IHDR, one IDAT, the text runs' chunk when
// rows.text has any, IEND. Tuned for speed like OpenCV's
// default (zlib level 1, run-length strategy, the "sub" row filter; report pages are mostly flat
// colour), with bands of 128 rows deflated in parallel into the one zlib stream. The same bytes
// on any number of threads. Throws InvalidInputError (naming `what`) for rows of inconsistent
// size, IoError if zlib fails.
std::string EncodePng(const PixelRows& rows, const std::string& what);

// EncodePng, then written atomically to `path` (a crash never leaves half a PNG).
void WritePngFile(const PixelRows& rows, const std::filesystem::path& path);

// A decoded PNG as packed 8-bit RGB rows (3 * width bytes each).
struct PngImage {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;
  // Bytes of pixel (x, y): [0] red, [1] green, [2] blue.
  const uint8_t* At(int x, int y) const {
    return rgb.data() + (static_cast<size_t>(y) * width + x) * 3;
  }
};

// Reads any PNG (grey, palette, 16-bit and alpha are converted to 8-bit RGB; alpha is dropped).
// Throws IoError naming `path` when it cannot be opened or is not a valid PNG.
PngImage ReadPngFile(const std::filesystem::path& path);

}  // namespace lensqc::reports
