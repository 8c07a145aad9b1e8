#include "reports/png.h"

#include <png.h>
#include <zlib.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <csetjmp>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string_view>
#include <vector>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/parallel.h"

namespace lensqc::reports {
namespace {

// libpng reports errors through a callback that must not return; it longjmps back to the
// setjmp in the calling function, which then throws (exceptions must not cross libpng's C
// frames). The message is kept for the exception.
struct ErrorState {
  std::string message;
};

[[noreturn]] void OnError(png_structp png, png_const_charp message) {
  auto* state = static_cast<ErrorState*>(png_get_error_ptr(png));
  if (state) state->message = message ? message : "unknown libpng error";
  png_longjmp(png, 1);
}

void OnWarning(png_structp, png_const_charp) {}  // warnings (e.g. a bad ancillary chunk) are not fatal

void AppendBigEndian32(std::string& out, uint32_t v) {
  for (int shift = 24; shift >= 0; shift -= 8) out += static_cast<char>((v >> shift) & 0xff);
}

// One chunk: length, type, data, CRC-32 of type and data.
void AppendChunk(std::string& out, const char type[4], std::string_view data) {
  AppendBigEndian32(out, static_cast<uint32_t>(data.size()));
  const size_t at = out.size();
  out.append(type, 4);
  out.append(data);
  const auto* bytes = reinterpret_cast<const Bytef*>(out.data() + at);
  AppendBigEndian32(out, static_cast<uint32_t>(crc32(0L, bytes, static_cast<uInt>(out.size() - at))));
}

// Rows per independently deflated band: small enough that a band's buffers (its filtered rows
// and the deflater's output, some 150 KB each for the report page) are the same few pages again
// from band to band, not fresh memory (a page's first touch is the costly part of a small check).
constexpr int kBandRows = 32;

// Rows [y0, y1) filtered ("sub": each byte minus the one three to its left, the filter byte 1
// first) into RGB order, then raw-deflated (zlib level 1, run-length strategy) as a part of one
// stream: flushed to a byte boundary if more follows, finished if it is the last.
struct Band {
  std::string deflated;
  uLong adler = 0;
  size_t filtered_bytes = 0;
};

Band DeflateBand(const PixelRows& rows, int y0, int y1, bool last) {
  const size_t row_bytes = 1 + 3 * static_cast<size_t>(rows.width);
  const size_t filtered_bytes = row_bytes * static_cast<size_t>(y1 - y0);
  // Not zero-filled: every byte is written before it is read.
  const std::unique_ptr<uint8_t[]> filtered(new uint8_t[filtered_bytes]);
  const bool bgr = rows.order == ChannelOrder::kBgr;
  const size_t row_values = 3 * static_cast<size_t>(rows.width);
  for (int y = y0; y < y1; ++y) {
    const uint8_t* in = rows.data + static_cast<size_t>(y) * rows.stride_bytes;
    uint8_t* out = filtered.get() + static_cast<size_t>(y - y0) * row_bytes;
    out[0] = 1;  // filter type "sub": each byte minus the one a pixel to its left
    uint8_t* sub = out + 1;
    if (bgr) {  // swapped to RGB on the way
      for (size_t i = 0; i < row_values; i += 3) {
        sub[i] = in[i + 2], sub[i + 1] = in[i + 1], sub[i + 2] = in[i];
      }
    } else {
      std::memcpy(sub, in, row_values);
    }
    // From the right, so that each byte's left neighbour is still the pixel's value (a loop the
    // compiler vectorises: 10 MB of page filtered in a few ms, not 30).
    for (size_t i = row_values; i-- > 3;) sub[i] = static_cast<uint8_t>(sub[i] - sub[i - 3]);
  }
  Band band;
  band.filtered_bytes = filtered_bytes;
  band.adler = adler32(adler32(0L, Z_NULL, 0), filtered.get(), static_cast<uInt>(filtered_bytes));
  z_stream z{};
  if (deflateInit2(&z, Z_BEST_SPEED, Z_DEFLATED, -15, 8, Z_RLE) != Z_OK)
    throw IoError("PNG encoding: zlib could not start");
  const size_t bound = deflateBound(&z, static_cast<uLong>(filtered_bytes)) + 16;
  const std::unique_ptr<uint8_t[]> deflated(new uint8_t[bound]);  // only its output is touched
  z.next_in = filtered.get();
  z.avail_in = static_cast<uInt>(filtered_bytes);
  z.next_out = deflated.get();
  z.avail_out = static_cast<uInt>(bound);
  const int rc = deflate(&z, last ? Z_FINISH : Z_SYNC_FLUSH);
  const bool done = last ? rc == Z_STREAM_END : rc == Z_OK && z.avail_in == 0;
  band.deflated.assign(reinterpret_cast<const char*>(deflated.get()), z.total_out);
  deflateEnd(&z);
  if (!done) throw IoError("PNG encoding: zlib failed");
  return band;
}

}  // namespace

// Numbers with '.' whatever the locale (to_chars and from_chars, not printf and scanf).
std::string SerializeTextRuns(const std::vector<TextRun>& runs) {
  std::string out;
  for (const TextRun& run : runs) {
    for (float v : {run.x, run.y, run.size, run.width}) {
      char buf[32];
      out.append(buf, std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, 1).ptr);
      out += ' ';
    }
    out.back() = '\t';
    for (char c : run.text) out += c == '\n' || c == '\t' || c == '\r' ? ' ' : c;
    out += '\n';
  }
  return out;
}

std::vector<TextRun> ParseTextRuns(std::string_view bytes) {
  std::vector<TextRun> runs;
  while (!bytes.empty()) {
    const size_t end = std::min(bytes.find('\n'), bytes.size());
    const std::string_view line = bytes.substr(0, end);
    bytes.remove_prefix(std::min(bytes.size(), end + 1));
    const size_t tab = line.find('\t');
    if (tab == std::string_view::npos) continue;
    TextRun run;
    const char* at = line.data();
    const char* const stop = line.data() + tab;
    bool ok = true;
    for (float* v : {&run.x, &run.y, &run.size, &run.width}) {
      while (at < stop && *at == ' ') ++at;
      const auto [next, ec] = std::from_chars(at, stop, *v);
      ok = ok && ec == std::errc() && std::isfinite(*v);
      at = next;
    }
    if (!ok) continue;
    run.text = std::string(line.substr(tab + 1));
    runs.push_back(std::move(run));
  }
  return runs;
}

std::string EncodePng(const PixelRows& rows, const std::string& what) {
  if (!rows.data || rows.width <= 0 || rows.height <= 0 ||
      rows.stride_bytes < static_cast<size_t>(rows.width) * 3)
    throw InvalidInputError(what + ": image of inconsistent size");
  if (rows.width > (1 << 24) || rows.height > (1 << 24))
    throw InvalidInputError(what + ": image too large for one PNG");
  // The pixels as one zlib stream made of bands deflated in parallel (as pigz does): each band
  // ends on a byte boundary, its Adler-32 combined with the others'. The bands are fixed row
  // ranges, so the bytes do not depend on the number of threads; the run-length strategy looks
  // only one byte back, so nothing is lost at a band's start.
  const int bands = (rows.height + kBandRows - 1) / kBandRows;
  std::vector<Band> parts(static_cast<size_t>(bands));
  try {
    ParallelFor(parts.size(), [&](size_t begin, size_t end) {
      for (size_t b = begin; b < end; ++b) {
        const int y0 = static_cast<int>(b) * kBandRows;
        parts[b] = DeflateBand(rows, y0, std::min(rows.height, y0 + kBandRows),
                               b + 1 == parts.size());
      }
    }, {.min_items_per_thread = 1, .chunk = 1});
  } catch (const IoError& e) {
    throw IoError(what + ": " + e.what());
  }
  size_t deflated_bytes = 0;
  for (const Band& band : parts) deflated_bytes += band.deflated.size();
  std::string idat = "\x78\x01";  // zlib header: deflate, 32 KiB window, fastest
  idat.reserve(deflated_bytes + 6);
  uLong adler = adler32(0L, Z_NULL, 0);
  for (const Band& band : parts) {
    idat += band.deflated;
    adler = adler32_combine(adler, band.adler, static_cast<z_off_t>(band.filtered_bytes));
  }
  AppendBigEndian32(idat, static_cast<uint32_t>(adler));

  std::string out = "\x89PNG\r\n\x1a\n";
  out.reserve(idat.size() + (rows.text ? 2 * rows.text->size() * 32 : 0) + 1024);
  std::string ihdr;
  AppendBigEndian32(ihdr, static_cast<uint32_t>(rows.width));
  AppendBigEndian32(ihdr, static_cast<uint32_t>(rows.height));
  ihdr += std::string("\x08\x02\x00\x00\x00", 5);  // 8 bits, RGB, deflate, filters, no interlace
  AppendChunk(out, "IHDR", ihdr);
  AppendChunk(out, "IDAT", idat);
  if (rows.text && !rows.text->empty()) AppendChunk(out, kTextRunChunk, SerializeTextRuns(*rows.text));
  AppendChunk(out, "IEND", {});
  return out;
}

void WritePngFile(const PixelRows& rows, const std::filesystem::path& path) {
  WriteFileAtomically(path, EncodePng(rows, path.string()));
}

PngImage ReadPngFile(const std::filesystem::path& path) {
  std::unique_ptr<FILE, int (*)(FILE*)> file(std::fopen(path.c_str(), "rb"), std::fclose);
  if (!file) throw IoError(path.string() + ": cannot open");
  ErrorState state;
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &state, OnError, OnWarning);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!info) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    throw IoError(path.string() + ": PNG decoding failed (out of memory)");
  }
  PngImage image;
  std::vector<png_bytep> row_pointers;
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw IoError(path.string() + ": not a valid PNG: " + state.message);
  }
  png_init_io(png, file.get());
  png_read_info(png, info);
  // Normalise every colour type and depth to 8-bit RGB.
  const png_byte color = png_get_color_type(png, info);
  if (png_get_bit_depth(png, info) == 16) png_set_strip_16(png);
  if (color == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if (color == PNG_COLOR_TYPE_GRAY || color == PNG_COLOR_TYPE_GRAY_ALPHA) {
    png_set_expand_gray_1_2_4_to_8(png);
    png_set_gray_to_rgb(png);
  }
  png_set_strip_alpha(png);
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  image.width = static_cast<int>(png_get_image_width(png, info));
  image.height = static_cast<int>(png_get_image_height(png, info));
  if (png_get_rowbytes(png, info) != static_cast<size_t>(image.width) * 3) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw IoError(path.string() + ": PNG of an unsupported pixel format");
  }
  image.rgb.resize(static_cast<size_t>(image.width) * image.height * 3);
  row_pointers.resize(static_cast<size_t>(image.height));
  for (int y = 0; y < image.height; ++y)
    row_pointers[static_cast<size_t>(y)] = image.rgb.data() + static_cast<size_t>(y) * image.width * 3;
  png_read_image(png, row_pointers.data());
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  return image;
}

}  // namespace lensqc::reports
