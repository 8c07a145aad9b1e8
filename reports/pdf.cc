#include "reports/pdf.h"

#include <algorithm>
#include <charconv>
#include <cstdint>
#include <string_view>
#include <vector>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"

namespace lensqc::reports {
namespace {

// A PDF literal string in PDFDocEncoding: printable ASCII kept, the rest replaced by '?', and the
// three characters the syntax gives a meaning ('(', ')', '\') escaped.
std::string PdfString(const std::string& text) {
  std::string out = "(";
  for (unsigned char c : text) {
    if (c == '(' || c == ')' || c == '\\') out += '\\';
    out += c >= 0x20 && c < 0x7f ? static_cast<char>(c) : '?';
  }
  return out + ")";
}

// A number as PDF writes it: fixed, two decimals, '.' whatever the locale.
std::string PdfNumber(double v) {
  char buf[32];
  const auto end = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, 2).ptr;
  return std::string(buf, end);
}

uint32_t BigEndian32(std::string_view bytes, size_t at) {
  return static_cast<uint32_t>(static_cast<unsigned char>(bytes[at])) << 24 |
         static_cast<uint32_t>(static_cast<unsigned char>(bytes[at + 1])) << 16 |
         static_cast<uint32_t>(static_cast<unsigned char>(bytes[at + 2])) << 8 |
         static_cast<uint32_t>(static_cast<unsigned char>(bytes[at + 3]));
}

// What the PDF needs of a PNG: its size and its IDAT chunks' data, which together are one zlib
// stream of filtered rows, exactly what PDF's FlateDecode with PNG predictors reads.
struct PngStream {
  uint32_t width = 0, height = 0;
  std::string zlib;
};

PngStream ParsePng(std::string_view png, const std::string& what) {
  auto bad = [&](const std::string& why) {
    return InvalidInputError(what + ": the page image is not a PNG lensqc wrote: " + why);
  };
  static constexpr std::string_view kSignature("\x89PNG\r\n\x1a\n", 8);
  if (png.substr(0, 8) != kSignature) throw bad("no PNG signature");
  PngStream s;
  bool header = false, end = false;
  for (size_t at = 8; !end;) {
    if (at + 12 > png.size()) throw bad("truncated chunk");
    const uint32_t length = BigEndian32(png, at);
    const std::string_view type = png.substr(at + 4, 4);
    if (length > png.size() - at - 12) throw bad("truncated chunk");
    const std::string_view data = png.substr(at + 8, length);
    if (type == "IHDR") {
      // 8-bit RGB, deflate, adaptive filtering, not interlaced: what EncodePng writes.
      if (length != 13 || data[8] != 8 || data[9] != 2 || data[10] != 0 || data[11] != 0 ||
          data[12] != 0)
        throw bad("not 8-bit RGB, non-interlaced");
      s.width = BigEndian32(data, 0);
      s.height = BigEndian32(data, 4);
      header = true;
    } else if (type == "IDAT") {
      s.zlib.append(data);
    } else if (type == "IEND") {
      end = true;
    }
    at += 12 + length;
  }
  if (!header || s.zlib.empty() || s.width == 0 || s.height == 0) throw bad("no image data");
  return s;
}

}  // namespace

std::string EncodePdfOfPng(std::string_view png, const PdfInfo& info, const std::string& what) {
  const PngStream image = ParsePng(png, what);
  // A4 in points; a 1 cm margin; the image scaled to fit, its aspect kept.
  const double w = image.width, h = image.height;
  const bool landscape = w > h;
  const double page_w = landscape ? 841.89 : 595.28, page_h = landscape ? 595.28 : 841.89;
  const double margin = 28.35;
  const double scale = std::min((page_w - 2 * margin) / w, (page_h - 2 * margin) / h);
  const double draw_w = scale * w, draw_h = scale * h;
  const std::string content = Str("q ", PdfNumber(draw_w), " 0 0 ", PdfNumber(draw_h), " ",
                                  PdfNumber((page_w - draw_w) / 2), " ",
                                  PdfNumber((page_h - draw_h) / 2), " cm /Im1 Do Q\n");
  std::string pdf = "%PDF-1.4\n%\xe2\xe3\xcf\xd3\n";
  std::vector<size_t> offsets;
  auto object = [&](const std::string& body) {
    offsets.push_back(pdf.size());
    pdf += Str(offsets.size(), " 0 obj\n", body, "\nendobj\n");
  };
  object("<< /Type /Catalog /Pages 2 0 R >>");
  object("<< /Type /Pages /Kids [ 3 0 R ] /Count 1 >>");
  object(Str("<< /Type /Page /Parent 2 0 R /MediaBox [ 0 0 ", PdfNumber(page_w), " ",
             PdfNumber(page_h),
             " ] /Resources << /XObject << /Im1 4 0 R >> >> /Contents 5 0 R >>"));
  object(Str("<< /Type /XObject /Subtype /Image /Width ", image.width, " /Height ", image.height,
             " /ColorSpace /DeviceRGB /BitsPerComponent 8 /Filter /FlateDecode /DecodeParms",
             " << /Predictor 15 /Colors 3 /BitsPerComponent 8 /Columns ", image.width,
             " >> /Length ", image.zlib.size(), " >>\nstream\n", image.zlib, "\nendstream"));
  object(Str("<< /Length ", content.size(), " >>\nstream\n", content, "endstream"));
  object(Str("<< /Title ", PdfString(info.title), " /Creator ", PdfString(info.creator),
             " /Producer (lensqc) >>"));
  const size_t xref = pdf.size();
  pdf += Str("xref\n0 ", offsets.size() + 1, "\n0000000000 65535 f \n");
  for (size_t offset : offsets) {
    std::string digits = std::to_string(offset);
    pdf += std::string(10 - std::min<size_t>(10, digits.size()), '0') + digits + " 00000 n \n";
  }
  pdf += Str("trailer\n<< /Size ", offsets.size() + 1, " /Root 1 0 R /Info ", offsets.size(),
             " 0 R >>\nstartxref\n", xref, "\n%%EOF\n");
  return pdf;
}

std::string EncodePdf(const PixelRows& rows, const PdfInfo& info, const std::string& what) {
  if (!rows.data || rows.width <= 0 || rows.height <= 0 ||
      rows.stride_bytes < 3 * static_cast<size_t>(rows.width))
    throw InvalidInputError(Str(what, ": no image to write as PDF (", rows.width, " x ",
                                rows.height, " px, ", rows.stride_bytes, " bytes a row)"));
  return EncodePdfOfPng(EncodePng(rows, what), info, what);
}

void WritePdfFile(const PixelRows& rows, const PdfInfo& info, const std::filesystem::path& path) {
  WriteFileAtomically(path, EncodePdf(rows, info, path.string()));
}

}  // namespace lensqc::reports
