// One-page PDF files of a rendered page, for a lab that files its reports as PDF: the page's
// pixels as one image centred on an A4 page (landscape when the image is wider than tall). The
// image is the page's PNG itself: its IDAT data are one zlib stream of PNG-filtered rows, which a
// PDF image reads as /FlateDecode with /Predictor 15, so the PDF costs no second compression
// (libharu, used before, deflated the raw pixels again at zlib's default level: 0.12-0.20 s a
// report page on the station's latency path) and its pixels are the PNG's, bit for bit. The file
// is the few objects of a one-image page (PDF 1.4, ISO 32000-1 7.4.4.4 for the predictor).
// Over the image lies the page's text (the PNG's text-run chunk, EncodePng from RowsOf of a
// rendered page) as invisible text in Helvetica (render mode 3, the way a scanned page is made
// searchable): the look is the image's, and a reader finds, selects and copies the text where
// it is drawn. Helvetica is one of the standard 14 fonts, not embedded; WinAnsiEncoding with a
// ToUnicode map carries µ ° ± ² and Δ σ ≤ ≥ → (see pdf.cc); other signs become '?'.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

#include "reports/png.h"  // PixelRows

namespace lensqc::reports {

struct PdfInfo {
  std::string title;    // document title (e.g. "lensqc check L-001 pass"); printable ASCII kept
  std::string creator;  // the program ("lensqc 0.1.0")
};

// The PDF file's bytes around a PNG that EncodePng wrote (8-bit RGB, not interlaced), with the
// text layer of its text-run chunk if it has one. Throws
// InvalidInputError (naming `what`) for anything else.
std::string EncodePdfOfPng(std::string_view png, const PdfInfo& info, const std::string& what);

// EncodePng, then EncodePdfOfPng. Throws InvalidInputError (naming `what`) for rows of
// inconsistent size, IoError if libpng fails.
std::string EncodePdf(const PixelRows& rows, const PdfInfo& info, const std::string& what);

// EncodePdf, then written atomically to `path`.
void WritePdfFile(const PixelRows& rows, const PdfInfo& info, const std::filesystem::path& path);

}  // namespace lensqc::reports
