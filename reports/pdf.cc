#include "reports/pdf.h"

#include <algorithm>
#include <cstdio>
#include <utility>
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
  std::vector<TextRun> text;  // from the text runs' chunk (EncodePng), if any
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
    } else if (type == std::string_view(kTextRunChunk, 4)) {
      s.text = ParseTextRuns(data);
    } else if (type == "IEND") {
      end = true;
    }
    at += 12 + length;
  }
  if (!header || s.zlib.empty() || s.width == 0 || s.height == 0) throw bad("no image data");
  return s;
}

// The text layer's font: Helvetica, one of the PDF's standard 14 fonts (ISO 32000-1 9.6.2.2:
// every reader has it, so it is not embedded), in WinAnsiEncoding, which holds the Latin-1 signs
// lensqc writes (µ ° ± ² · ×) and the dashes and quotes. Five codes WinAnsi leaves unused carry
// the Greek and mathematical signs it lacks (/Differences), and a ToUnicode map names every code
// used, so that text extraction gives "Δ" back, not a glyph name's guess.
struct ExtraSign {
  char32_t code_point;
  unsigned char code;
  const char* glyph;
};
constexpr ExtraSign kExtraSigns[] = {{U'\u0394', 0x81, "Delta"},
                                     {U'\u03C3', 0x8D, "sigma"},
                                     {U'\u2264', 0x8F, "lessequal"},
                                     {U'\u2265', 0x90, "greaterequal"},
                                     {U'\u2192', 0x9D, "arrowright"}};

// WinAnsiEncoding's codes 0x80-0x9F that lensqc's text may hold, by code point.
constexpr std::pair<char32_t, unsigned char> kWinAnsiHigh[] = {
    {U'\u2026', 0x85}, {U'\u2018', 0x91}, {U'\u2019', 0x92}, {U'\u201C', 0x93},
    {U'\u201D', 0x94}, {U'\u2022', 0x95}, {U'\u2013', 0x96}, {U'\u2014', 0x97}};

// The next code point of UTF-8 `s` from `i` (advanced past it); U+FFFD for a malformed byte.
char32_t NextCodePoint(std::string_view s, size_t& i) {
  const unsigned char c = static_cast<unsigned char>(s[i++]);
  const int extra = c < 0x80 ? 0 : (c & 0xE0) == 0xC0 ? 1 : (c & 0xF0) == 0xE0 ? 2
                  : (c & 0xF8) == 0xF0 ? 3 : -1;
  if (extra < 0) return U'\uFFFD';
  char32_t cp = extra == 0 ? c : c & (0x3F >> extra);
  for (int k = 0; k < extra; ++k) {
    if (i >= s.size() || (static_cast<unsigned char>(s[i]) & 0xC0) != 0x80) return U'\uFFFD';
    cp = cp << 6 | (static_cast<unsigned char>(s[i++]) & 0x3F);
  }
  return cp;
}

// The font's code for a code point: ASCII and Latin-1 as themselves, the signs above, '?' else.
// U+2212 (minus) is written as the hyphen-minus that Helvetica sets for it.
unsigned char WinAnsiCode(char32_t cp) {
  if (cp == U'\u2212') return '-';
  if ((cp >= 0x20 && cp < 0x7F) || (cp >= 0xA0 && cp <= 0xFF)) return static_cast<unsigned char>(cp);
  for (const auto& [point, code] : kWinAnsiHigh)
    if (point == cp) return code;
  for (const ExtraSign& sign : kExtraSigns)
    if (sign.code_point == cp) return sign.code;
  return '?';
}

// Helvetica's advance widths (its AFM, 1/1000 em) of ASCII 0x20-0x7E; 556 for the rest but the
// few signs named.
constexpr short kHelveticaAscii[95] = {
    278, 278, 355, 556, 556, 889, 667, 191, 333, 333, 389, 584, 278, 333, 278, 278, 556, 556, 556,
    556, 556, 556, 556, 556, 556, 556, 278, 278, 584, 584, 584, 556, 1015, 667, 667, 722, 722, 667,
    611, 778, 722, 278, 500, 667, 556, 833, 722, 778, 667, 778, 722, 667, 611, 722, 667, 944, 667,
    667, 611, 278, 278, 278, 469, 556, 333, 556, 556, 500, 556, 556, 278, 556, 556, 222, 222, 500,
    222, 833, 556, 556, 556, 556, 333, 500, 278, 556, 500, 722, 500, 500, 500, 334, 260, 334, 584};

int HelveticaWidth(unsigned char code) {
  if (code >= 0x20 && code < 0x7F) return kHelveticaAscii[code - 0x20];
  switch (code) {
    case 0xB0: return 400;  // degree
    case 0xB1: case 0xD7: return 584;  // plusminus, multiply
    case 0xB2: return 333;  // twosuperior
    case 0xB7: return 278;  // periodcentered
    case 0x91: case 0x92: return 222;
    case 0x93: case 0x94: return 333;
    case 0x95: return 350;
    case 0x85: case 0x97: return 1000;
    case 0x81: return 612;  // Delta
    default: return 556;
  }
}

// The text in the font's codes, as a PDF literal string (bytes outside ASCII as octal escapes),
// and its width in 1/1000 em.
std::pair<std::string, int> PdfTextString(std::string_view text) {
  std::string out = "(";
  int width = 0;
  for (size_t i = 0; i < text.size();) {
    const unsigned char c = WinAnsiCode(NextCodePoint(text, i));
    width += HelveticaWidth(c);
    if (c == '(' || c == ')' || c == '\\') {
      out += '\\';
      out += static_cast<char>(c);
    } else if (c >= 0x20 && c < 0x7F) {
      out += static_cast<char>(c);
    } else {
      const char octal[] = {'\\', static_cast<char>('0' + (c >> 6)),
                            static_cast<char>('0' + ((c >> 3) & 7)),
                            static_cast<char>('0' + (c & 7)), 0};
      out += octal;
    }
  }
  return {out + ")", width};
}

// The content stream's text layer: each run set in invisible text (render mode 3, ISO 32000-1
// 9.3.6) on its baseline over the image, its size the drawn text's and its width stretched
// (Tz) to the drawn width, so that a reader's search and selection fall on the image's text.
// `scale` points a pixel; the image's top left at (left, top) points.
std::string TextLayer(const std::vector<TextRun>& runs, double scale, double left, double top) {
  std::string out;
  for (const TextRun& run : runs) {
    const auto [string, em_width] = PdfTextString(run.text);
    const double size = std::max(1.0, scale * run.size);
    const double natural = em_width / 1000.0 * size;
    const double stretch =
        natural > 0 && run.width > 0 ? std::clamp(100.0 * scale * run.width / natural, 10.0, 1000.0)
                                     : 100.0;
    out += Str("BT 3 Tr /F1 ", PdfNumber(size), " Tf ", PdfNumber(stretch), " Tz 1 0 0 1 ",
               PdfNumber(left + scale * run.x), " ", PdfNumber(top - scale * run.y), " Tm ",
               string, " Tj ET\n");
  }
  return out;
}

// The ToUnicode CMap (ISO 32000-1 9.10.3) of the codes TextLayer writes.
std::string ToUnicodeCMap() {
  std::string map =
      "/CIDInit /ProcSet findresource begin 12 dict begin begincmap\n"
      "/CIDSystemInfo << /Registry (Adobe) /Ordering (UCS) /Supplement 0 >> def\n"
      "/CMapName /lensqc-WinAnsi def /CMapType 2 def\n"
      "1 begincodespacerange <00> <FF> endcodespacerange\n";
  std::vector<std::pair<unsigned, unsigned>> chars;
  for (const auto& [point, code] : kWinAnsiHigh) chars.emplace_back(code, point);
  for (const ExtraSign& sign : kExtraSigns) chars.emplace_back(sign.code, sign.code_point);
  char line[32];
  map += Str(chars.size(), " beginbfchar\n");
  for (const auto& [code, point] : chars) {
    std::snprintf(line, sizeof line, "<%02X> <%04X>\n", code, point);
    map += line;
  }
  map += "endbfchar\n2 beginbfrange\n<20> <7E> <0020>\n<A0> <FF> <00A0>\nendbfrange\n";
  return map + "endcmap CMapName currentdict /CMap defineresource pop end end\n";
}

std::string FontDictionary(size_t to_unicode_object) {
  std::string differences;
  for (const ExtraSign& sign : kExtraSigns) differences += Str(" ", int{sign.code}, " /", sign.glyph);
  return Str("<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding << /Type /Encoding",
             " /BaseEncoding /WinAnsiEncoding /Differences [", differences, " ] >> /ToUnicode ",
             to_unicode_object, " 0 R >>");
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
  const double left = (page_w - draw_w) / 2, bottom = (page_h - draw_h) / 2;
  const std::string content =
      Str("q ", PdfNumber(draw_w), " 0 0 ", PdfNumber(draw_h), " ", PdfNumber(left), " ",
          PdfNumber(bottom), " cm /Im1 Do Q\n",
          TextLayer(image.text, scale, left, bottom + draw_h));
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
             " ] /Resources << /XObject << /Im1 4 0 R >> /Font << /F1 7 0 R >> >>",
             " /Contents 5 0 R >>"));
  object(Str("<< /Type /XObject /Subtype /Image /Width ", image.width, " /Height ", image.height,
             " /ColorSpace /DeviceRGB /BitsPerComponent 8 /Filter /FlateDecode /DecodeParms",
             " << /Predictor 15 /Colors 3 /BitsPerComponent 8 /Columns ", image.width,
             " >> /Length ", image.zlib.size(), " >>\nstream\n", image.zlib, "\nendstream"));
  object(Str("<< /Length ", content.size(), " >>\nstream\n", content, "endstream"));
  object(Str("<< /Title ", PdfString(info.title), " /Creator ", PdfString(info.creator),
             " /Producer (lensqc) >>"));
  const std::string cmap = ToUnicodeCMap();
  object(FontDictionary(8));
  object(Str("<< /Length ", cmap.size(), " >>\nstream\n", cmap, "endstream"));
  const size_t xref = pdf.size();
  pdf += Str("xref\n0 ", offsets.size() + 1, "\n0000000000 65535 f \n");
  for (size_t offset : offsets) {
    std::string digits = std::to_string(offset);
    pdf += std::string(10 - std::min<size_t>(10, digits.size()), '0') + digits + " 00000 n \n";
  }
  pdf += Str("trailer\n<< /Size ", offsets.size() + 1,
             " /Root 1 0 R /Info 6 0 R >>\nstartxref\n", xref, "\n%%EOF\n");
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
