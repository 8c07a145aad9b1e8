// One-page PDF files of a rendered page, for a lab that files its reports as PDF: the page's
// pixels as one Flate-compressed image, centred on an A4 page (landscape when the image is wider
// than tall), written through libharu (Debian libhpdf), whose only dependencies are zlib and
// libpng. The PDF is drawn by the same code as the PNG, so the two never disagree.
#pragma once

#include <filesystem>
#include <string>

#include "reports/png.h"  // PixelRows

namespace lensqc::reports {

struct PdfInfo {
  std::string title;    // document title (e.g. "lensqc check L-001 pass"); printable ASCII kept
  std::string creator;  // the program ("lensqc 0.1.0")
};

// The PDF file's bytes. Throws InvalidInputError (naming `what`) for rows of inconsistent size,
// IoError if libharu fails.
std::string EncodePdf(const PixelRows& rows, const PdfInfo& info, const std::string& what);

// EncodePdf, then written atomically to `path`.
void WritePdfFile(const PixelRows& rows, const PdfInfo& info, const std::filesystem::path& path);

}  // namespace lensqc::reports
