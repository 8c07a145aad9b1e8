#include "reports/png.h"

#include <png.h>
#include <zlib.h>

#include <csetjmp>
#include <cstdio>
#include <memory>

#include "core/atomic_file.h"
#include "core/errors.h"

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

void AppendBytes(png_structp png, png_bytep data, png_size_t size) {
  static_cast<std::string*>(png_get_io_ptr(png))->append(reinterpret_cast<const char*>(data), size);
}

void NoFlush(png_structp) {}

}  // namespace

std::string EncodePng(const PixelRows& rows, const std::string& what) {
  if (!rows.data || rows.width <= 0 || rows.height <= 0 ||
      rows.stride_bytes < static_cast<size_t>(rows.width) * 3)
    throw InvalidInputError(what + ": image of inconsistent size");
  ErrorState state;
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &state, OnError, OnWarning);
  png_infop info = png ? png_create_info_struct(png) : nullptr;
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    throw IoError(what + ": PNG encoding failed (out of memory)");
  }
  std::string out;
  // Everything libpng may longjmp over is declared above this point and has a trivial or
  // already-constructed state (no objects are created between setjmp and the calls).
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    throw IoError(what + ": PNG encoding failed: " + state.message);
  }
  png_set_write_fn(png, &out, AppendBytes, NoFlush);
  png_set_IHDR(png, info, static_cast<png_uint_32>(rows.width), static_cast<png_uint_32>(rows.height),
               8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_BASE,
               PNG_FILTER_TYPE_BASE);
  png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_SUB);
  png_set_compression_level(png, Z_BEST_SPEED);
  png_set_compression_strategy(png, Z_RLE);
  png_write_info(png, info);
  if (rows.order == ChannelOrder::kBgr) png_set_bgr(png);
  for (int y = 0; y < rows.height; ++y)
    png_write_row(png, const_cast<png_bytep>(rows.data + static_cast<size_t>(y) * rows.stride_bytes));
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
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
