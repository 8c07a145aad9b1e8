#include "reports/pdf.h"

#include <hpdf.h>

#include <algorithm>
#include <cstring>
#include <memory>
#include <type_traits>
#include <vector>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"

namespace lensqc::reports {
namespace {

// libharu reports errors through a callback; the first one is kept and turned into an IoError.
struct HpdfError {
  HPDF_STATUS code = HPDF_OK;
  HPDF_STATUS detail = 0;
};

void OnHpdfError(HPDF_STATUS code, HPDF_STATUS detail, void* user) {
  auto* error = static_cast<HpdfError*>(user);
  if (error->code == HPDF_OK) *error = {code, detail};
}

// PDF text strings here are PDFDocEncoding: keep printable ASCII, replace the rest.
std::string PdfText(const std::string& text) {
  std::string out;
  for (unsigned char c : text) out += c >= 0x20 && c < 0x7f ? static_cast<char>(c) : '?';
  return out;
}

using Document = std::unique_ptr<std::remove_pointer_t<HPDF_Doc>, decltype(&HPDF_Free)>;

}  // namespace

std::string EncodePdf(const PixelRows& rows, const PdfInfo& info, const std::string& what) {
  if (!rows.data || rows.width <= 0 || rows.height <= 0 ||
      rows.stride_bytes < 3 * static_cast<size_t>(rows.width))
    throw InvalidInputError(Str(what, ": no image to write as PDF (", rows.width, " x ",
                                rows.height, " px, ", rows.stride_bytes, " bytes a row)"));
  // Packed RGB rows, as libharu's raw image wants them.
  const size_t w = static_cast<size_t>(rows.width), h = static_cast<size_t>(rows.height);
  std::vector<HPDF_BYTE> rgb(3 * w * h);
  for (size_t y = 0; y < h; ++y) {
    const uint8_t* in = rows.data + y * rows.stride_bytes;
    HPDF_BYTE* out = rgb.data() + 3 * w * y;
    if (rows.order == ChannelOrder::kRgb) {
      std::memcpy(out, in, 3 * w);
    } else {
      for (size_t x = 0; x < w; ++x) {
        out[3 * x] = in[3 * x + 2];
        out[3 * x + 1] = in[3 * x + 1];
        out[3 * x + 2] = in[3 * x];
      }
    }
  }
  HpdfError error;
  const Document pdf(HPDF_New(OnHpdfError, &error), &HPDF_Free);
  if (!pdf) throw IoError(what + ": libharu could not start a PDF document");
  HPDF_SetCompressionMode(pdf.get(), HPDF_COMP_ALL);
  HPDF_SetInfoAttr(pdf.get(), HPDF_INFO_TITLE, PdfText(info.title).c_str());
  HPDF_SetInfoAttr(pdf.get(), HPDF_INFO_CREATOR, PdfText(info.creator).c_str());
  HPDF_Page page = HPDF_AddPage(pdf.get());
  // A4 in points; a 1 cm margin; the image scaled to fit, its aspect kept.
  const bool landscape = w > h;
  const double page_w = landscape ? 841.89 : 595.28, page_h = landscape ? 595.28 : 841.89;
  const double margin = 28.35;
  const double scale = std::min((page_w - 2 * margin) / double(w), (page_h - 2 * margin) / double(h));
  const double draw_w = scale * double(w), draw_h = scale * double(h);
  HPDF_STATUS status = HPDF_OK;
  if (page) {
    HPDF_Page_SetWidth(page, static_cast<HPDF_REAL>(page_w));
    HPDF_Page_SetHeight(page, static_cast<HPDF_REAL>(page_h));
    HPDF_Image image = HPDF_LoadRawImageFromMem(pdf.get(), rgb.data(), static_cast<HPDF_UINT>(w),
                                                static_cast<HPDF_UINT>(h), HPDF_CS_DEVICE_RGB, 8);
    if (image)
      status = HPDF_Page_DrawImage(page, image, static_cast<HPDF_REAL>((page_w - draw_w) / 2),
                                   static_cast<HPDF_REAL>((page_h - draw_h) / 2),
                                   static_cast<HPDF_REAL>(draw_w), static_cast<HPDF_REAL>(draw_h));
  }
  if (error.code == HPDF_OK && status == HPDF_OK) HPDF_SaveToStream(pdf.get());
  std::string bytes;
  if (error.code == HPDF_OK) {
    HPDF_UINT32 size = HPDF_GetStreamSize(pdf.get());
    bytes.resize(size);
    HPDF_ResetStream(pdf.get());
    HPDF_UINT32 read = size;
    const HPDF_STATUS r = HPDF_ReadFromStream(pdf.get(), reinterpret_cast<HPDF_BYTE*>(bytes.data()), &read);
    // The stream's end is reported as HPDF_STREAM_EOF together with the last bytes.
    if (r != HPDF_OK && r != HPDF_STREAM_EOF) error = {r, 0};
    if (error.code == HPDF_STREAM_EOF) error = {};
    bytes.resize(read);
  }
  if (error.code != HPDF_OK || bytes.rfind("%PDF-", 0) != 0)
    throw IoError(Str(what, ": libharu could not write the PDF (error 0x", std::hex, error.code,
                      ", detail ", std::dec, error.detail, ")"));
  return bytes;
}

void WritePdfFile(const PixelRows& rows, const PdfInfo& info, const std::filesystem::path& path) {
  WriteFileAtomically(path, EncodePdf(rows, info, path.string()));
}

}  // namespace lensqc::reports
