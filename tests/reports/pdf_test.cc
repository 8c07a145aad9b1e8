// The report as a one-page PDF through libharu: a known pattern's pixels come back exactly from
// the PDF's image stream (inflated with zlib, independently of libharu), the page is A4 in the
// image's orientation, the title is in the document information, and bad images are refused.
#include "reports/pdf.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <fstream>
#include <sstream>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc::reports {
namespace {

// The first image XObject's stream, inflated.
std::vector<uint8_t> ImageStream(const std::string& pdf, size_t expected_bytes) {
  const size_t image = pdf.find("/Subtype /Image");
  EXPECT_NE(image, std::string::npos);
  size_t begin = pdf.find("stream", image);
  EXPECT_NE(begin, std::string::npos);
  begin += 6;
  if (pdf[begin] == '\r') ++begin;
  if (pdf[begin] == '\n') ++begin;
  const size_t end = pdf.find("endstream", begin);
  std::vector<uint8_t> out(expected_bytes);
  uLongf size = expected_bytes;
  const int status = uncompress(out.data(), &size,
                                reinterpret_cast<const Bytef*>(pdf.data() + begin), end - begin);
  EXPECT_EQ(status, Z_OK);
  EXPECT_EQ(size, expected_bytes);
  return out;
}

TEST(Pdf, ThePixelsComeBackFromTheImageStreamInEitherChannelOrder) {
  const int w = 37, h = 23;
  std::vector<uint8_t> rgb(size_t(w) * h * 3), bgr(rgb.size());
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        rgb[(size_t(y) * w + x) * 3 + c] = testing::PatternByte(x, y, c);
        bgr[(size_t(y) * w + x) * 3 + 2 - c] = testing::PatternByte(x, y, c);
      }
  const PdfInfo info{"lensqc check L-001 pass", "lensqc test"};
  const std::string a = EncodePdf(PixelRows{rgb.data(), w, h, size_t(w) * 3, ChannelOrder::kRgb},
                                  info, "a.pdf");
  const std::string b = EncodePdf(PixelRows{bgr.data(), w, h, size_t(w) * 3, ChannelOrder::kBgr},
                                  info, "b.pdf");
  EXPECT_EQ(a.rfind("%PDF-", 0), 0u);
  EXPECT_NE(a.find("%%EOF", a.size() - 16), std::string::npos);
  EXPECT_NE(a.find("(lensqc check L-001 pass)"), std::string::npos);
  EXPECT_NE(a.find("/Width 37"), std::string::npos);
  EXPECT_NE(a.find("/Height 23"), std::string::npos);
  EXPECT_NE(a.find("/MediaBox [ 0 0 841.89"), std::string::npos);  // wider than tall: landscape
  EXPECT_EQ(ImageStream(a, rgb.size()), rgb);
  EXPECT_EQ(ImageStream(b, rgb.size()), rgb);
}

TEST(Pdf, ATallPageIsPortraitAndTheFileIsWrittenWhole) {
  const int w = 10, h = 30;
  std::vector<uint8_t> rgb(size_t(w) * h * 3, 200);
  const auto path = testing::ScratchDir() / "page.pdf";
  WritePdfFile(PixelRows{rgb.data(), w, h, size_t(w) * 3, ChannelOrder::kRgb}, {"t\x01\xc3\xa9", "c"},
               path);
  std::ifstream in(path, std::ios::binary);
  std::stringstream bytes;
  bytes << in.rdbuf();
  const std::string pdf = bytes.str();
  EXPECT_NE(pdf.find("/MediaBox [ 0 0 595.28"), std::string::npos);
  EXPECT_NE(pdf.find("(t?" "?" "?)"), std::string::npos);  // only printable ASCII in the title
  EXPECT_EQ(ImageStream(pdf, rgb.size()), rgb);
}

TEST(Pdf, NoImageIsRefusedNamingTheFile) {
  std::vector<uint8_t> rgb(30, 0);
  try {
    EncodePdf(PixelRows{rgb.data(), 10, 1, 5, ChannelOrder::kRgb}, {}, "x.pdf");
    FAIL();
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("x.pdf"), std::string::npos);
  }
  EXPECT_THROW(EncodePdf(PixelRows{nullptr, 1, 1, 3, ChannelOrder::kRgb}, {}, "y.pdf"),
               InvalidInputError);
}

}  // namespace
}  // namespace lensqc::reports
