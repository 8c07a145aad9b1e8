// The report as a one-page PDF around its PNG's image data: a known pattern's pixels come back
// exactly from the PDF's image stream (inflated with zlib and un-predicted here, independently of
// the writer, and extracted by poppler's pdfimages where it is installed), the page is A4 in the
// image's orientation, the title is in the document information, the cross-reference table points
// at every object, and bad images are refused naming the file. A rendered page's text lies over
// its image as a text layer that poppler's pdftotext reads back, signs outside ASCII included.
#include "reports/pdf.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "core/errors.h"
#include "reports/draw_text.h"
#include "reports/page.h"
#include "test_util.h"

namespace lensqc::reports {
namespace {

// Undoes the PNG row filters (RFC 2083 6) of 3-byte pixels: `filtered` holds `h` rows of a
// filter-type byte and 3 * w bytes.
std::vector<uint8_t> Unfilter(const std::vector<uint8_t>& filtered, size_t w, size_t h) {
  const size_t row = 3 * w;
  std::vector<uint8_t> out(row * h);
  for (size_t y = 0; y < h; ++y) {
    const uint8_t type = filtered[y * (row + 1)];
    const uint8_t* in = &filtered[y * (row + 1) + 1];
    uint8_t* o = &out[y * row];
    for (size_t i = 0; i < row; ++i) {
      const int a = i >= 3 ? o[i - 3] : 0, b = y ? o[i - row] : 0;
      const int c = i >= 3 && y ? o[i - row - 3] : 0;
      int pred = 0;
      if (type == 1) pred = a;
      if (type == 2) pred = b;
      if (type == 3) pred = (a + b) / 2;
      if (type == 4) {
        const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
        pred = pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      }
      o[i] = static_cast<uint8_t>(in[i] + pred);
    }
  }
  return out;
}

// The first image XObject's stream, inflated and un-predicted (/Predictor 15: PNG rows).
std::vector<uint8_t> ImageStream(const std::string& pdf, size_t w, size_t h) {
  const size_t image = pdf.find("/Subtype /Image");
  EXPECT_NE(image, std::string::npos);
  EXPECT_NE(pdf.find("/Predictor 15", image), std::string::npos);
  size_t begin = pdf.find("stream", image);
  EXPECT_NE(begin, std::string::npos);
  begin += 6;
  if (pdf[begin] == '\r') ++begin;
  if (pdf[begin] == '\n') ++begin;
  const size_t end = pdf.find("endstream", begin);
  const size_t expected_bytes = h * (3 * w + 1);
  std::vector<uint8_t> out(expected_bytes);
  uLongf size = expected_bytes;
  const int status = uncompress(out.data(), &size,
                                reinterpret_cast<const Bytef*>(pdf.data() + begin), end - begin);
  EXPECT_EQ(status, Z_OK);
  EXPECT_EQ(size, expected_bytes);
  return Unfilter(out, w, h);
}

// Every object the cross-reference table names starts where it says ("N 0 obj").
void ExpectCrossReferencesPointAtTheirObjects(const std::string& pdf) {
  const size_t startxref = pdf.rfind("startxref\n");
  ASSERT_NE(startxref, std::string::npos);
  const size_t xref = std::stoul(pdf.substr(startxref + 10));
  ASSERT_EQ(pdf.compare(xref, 5, "xref\n"), 0);
  std::istringstream table(pdf.substr(xref + 5));
  size_t first = 0, count = 0;
  table >> first >> count;
  ASSERT_GE(count, 6u);
  for (size_t k = 0; k < count; ++k) {
    std::string offset, generation, kind;
    table >> offset >> generation >> kind;
    ASSERT_EQ(offset.size(), 10u);
    if (k == 0) continue;
    EXPECT_EQ(kind, "n");
    EXPECT_EQ(pdf.substr(std::stoul(offset), std::to_string(k).size() + 6),
              std::to_string(k) + " 0 obj");
  }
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
  EXPECT_EQ(ImageStream(a, w, h), rgb);
  EXPECT_EQ(ImageStream(b, w, h), rgb);
  ExpectCrossReferencesPointAtTheirObjects(a);
}

TEST(Pdf, ATallPageIsPortraitAndTheFileIsWrittenWhole) {
  const int w = 10, h = 30;
  std::vector<uint8_t> rgb(size_t(w) * h * 3, 200);
  const auto path = testing::ScratchDir() / "page.pdf";
  WritePdfFile(PixelRows{rgb.data(), w, h, size_t(w) * 3, ChannelOrder::kRgb},
               {"t\x01\xc3\xa9 (a\\b)", "c"}, path);
  std::ifstream in(path, std::ios::binary);
  std::stringstream bytes;
  bytes << in.rdbuf();
  const std::string pdf = bytes.str();
  EXPECT_NE(pdf.find("/MediaBox [ 0 0 595.28"), std::string::npos);
  // Only printable ASCII in the title, and the string syntax's own characters escaped.
  EXPECT_NE(pdf.find("(t?" "?" "? \\(a\\\\b\\))"), std::string::npos);
  EXPECT_EQ(ImageStream(pdf, w, h), rgb);
  ExpectCrossReferencesPointAtTheirObjects(pdf);
}

// poppler's pdfimages, an independent reader, extracts the page image bit for bit.
TEST(Pdf, PopplerExtractsThePixelsExactly) {
  if (std::system("command -v pdfimages > /dev/null 2>&1") != 0)
    GTEST_SKIP() << "pdfimages (Debian poppler-utils, installed by scripts/install-deps.sh) absent";
  const int w = 53, h = 41;
  std::vector<uint8_t> rgb(size_t(w) * h * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) rgb[(size_t(y) * w + x) * 3 + c] = testing::PatternByte(x, y, c);
  const auto dir = testing::ScratchDir();
  WritePdfFile(PixelRows{rgb.data(), w, h, size_t(w) * 3, ChannelOrder::kRgb}, {"p", "c"},
               dir / "p.pdf");
  const std::string command = "pdfimages -png '" + (dir / "p.pdf").string() + "' '" +
                              (dir / "img").string() + "'";
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  const PngImage back = ReadPngFile(dir / "img-000.png");
  ASSERT_EQ(back.width, w);
  ASSERT_EQ(back.height, h);
  EXPECT_EQ(back.rgb, rgb);
}

// What `command` prints on stdout, and its exit status.
std::pair<std::string, int> PdfToolOutput(const std::string& command) {
  std::string out;
  FILE* pipe = ::popen(command.c_str(), "r");
  if (!pipe) return {"", -1};
  char buf[4096];
  for (size_t n; (n = std::fread(buf, 1, sizeof buf, pipe)) > 0;) out.append(buf, n);
  return {out, ::pclose(pipe)};
}

TEST(PdfText, TextRunsComeBackFromTheirChunk) {
  const std::vector<TextRun> runs = {{"PV 3.2 \xc2\xb5m", 10.5f, 20.25f, 14.0f, 80.0f},
                                     {"tab\there\nand line", 1, 2, 3, 4}};
  const std::vector<TextRun> back = ParseTextRuns(SerializeTextRuns(runs) + "junk line\n1 x\ty\n");
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].text, runs[0].text);
  EXPECT_FLOAT_EQ(back[0].x, 10.5f);
  EXPECT_NEAR(back[0].y, 20.25f, 0.051);  // one decimal
  EXPECT_FLOAT_EQ(back[0].size, 14.0f);
  EXPECT_FLOAT_EQ(back[0].width, 80.0f);
  EXPECT_EQ(back[1].text, "tab here and line");
}

// A page like a check's: the header, the verdict and a criteria table set as text over the
// image, found by pdftotext where it is drawn (issue 33.8), with µ, °, ± and Δ, in a valid file.
TEST(PdfText, ARenderedPagesTextIsFoundByPdftotext) {
  Page page;
  page.title = "lensqc check L-TEXT-0042 fail";
  page.header_lines = {"design pal.step, index 1.60, rotation 13.1\xc2\xb0 about the axis",
                       "reason: PV 12.4 \xc2\xb5m exceeds its limit 10 \xc2\xb5m"};
  page.panels.push_back(TextPanel{"criteria", {{"PV", "12.40 \xc2\xb5m (limit 10, U \xc2\xb1" "0.8)"},
                                               {"\xce\x94 mean sphere P95", "0.071 D"}}});
  page.panels.push_back(TextPanel{"statistics", {{"points used", "1834 of 1840"}}});
  page.columns = 2;
  page.panel_px = 300;
  const Image image = RenderPage(page);
  ASSERT_FALSE(image.text.empty());
  const std::string png = EncodePng(RowsOf(image), "r.png");
  const std::string pdf = EncodePdfOfPng(png, {"lensqc check L-TEXT-0042 fail", "c"}, "r.pdf");
  EXPECT_NE(pdf.find("/BaseFont /Helvetica"), std::string::npos);
  EXPECT_NE(pdf.find(" 3 Tr "), std::string::npos);  // invisible: the image is the look
  ExpectCrossReferencesPointAtTheirObjects(pdf);
  // The image is the same PNG's, the text chunk or not.
  const std::string plain = EncodePng(PixelRows{image.rgb.data(), image.width, image.height,
                                                3 * size_t(image.width), ChannelOrder::kRgb},
                                      "p.png");
  EXPECT_EQ(ImageStream(pdf, image.width, image.height), image.rgb);
  EXPECT_LT(plain.size(), png.size());

  if (std::system("command -v pdftotext > /dev/null 2>&1") != 0)
    GTEST_SKIP() << "pdftotext (Debian poppler-utils, installed by scripts/install-deps.sh) absent";
  const auto path = testing::ScratchDir() / "r.pdf";
  {
    std::ofstream out(path, std::ios::binary);
    out << pdf;
  }
  const auto [text, rc] = PdfToolOutput("pdftotext -enc UTF-8 '" + path.string() + "' -");
  ASSERT_EQ(rc, 0);
  for (const char* want : {"L-TEXT-0042", "fail", "12.40 \xc2\xb5m", "\xc2\xb1" "0.8",
                           "13.1\xc2\xb0", "\xce\x94 mean sphere P95", "0.071 D", "1834 of 1840",
                           "criteria", "statistics"})
    EXPECT_NE(text.find(want), std::string::npos) << want << " not in:\n" << text;
  // poppler reads the file without a complaint.
  const auto [complaints, info_rc] = PdfToolOutput("pdfinfo '" + path.string() + "' 2>&1 >/dev/null");
  EXPECT_EQ(info_rc, 0);
  EXPECT_EQ(complaints, "");
}

// A picture scaled into its cell (the reference-point table) brings its text along, scaled and
// placed with it; text drawn into a scratch image of no page is not recorded.
TEST(PdfText, AnImagePanelsTextIsPlacedWithThePicture) {
  Page page;
  page.title = "t";
  page.panel_px = 300;
  page.columns = 2;
  page.panels.push_back(TextPanel{"left", {}});
  ImagePanel picture{"table", 600, 200, std::vector<uint8_t>(600 * 200 * 3, 255)};
  picture.text = {{"DRP 1.23 D", 10, 20, 14, 80}};
  page.panels.push_back(picture);
  const Image image = RenderPage(page);
  const auto it = std::find_if(image.text.begin(), image.text.end(),
                               [](const TextRun& r) { return r.text == "DRP 1.23 D"; });
  ASSERT_NE(it, image.text.end());
  const float s = 292.0f / 600.0f;  // the picture fitted to the cell's width less 8 px
  EXPECT_NEAR(it->x, 300 + 4 + s * 10, 1.0);
  EXPECT_NEAR(it->width, s * 80, 0.5);
  EXPECT_NEAR(it->size, s * 14, 0.5);
  std::vector<TextRun> runs;
  cv::Mat scratch(50, 50, CV_8UC3);
  {
    const TextRecording recording(runs, image.rgb.data(), image.width, image.height,
                                  3 * size_t(image.width));
    DrawLabel(scratch, "elsewhere", {2, 20}, 0.5, cv::Scalar(0, 0, 0));
  }
  EXPECT_TRUE(runs.empty());
}

TEST(Pdf, APngOfAnotherKindIsRefusedNamingTheFile) {
  EXPECT_THROW(EncodePdfOfPng("not a png", {}, "z.pdf"), InvalidInputError);
  std::vector<uint8_t> rgb(12, 7);
  std::string png = EncodePng(PixelRows{rgb.data(), 2, 2, 6, ChannelOrder::kRgb}, "z.png");
  png.resize(png.size() / 2);  // truncated
  try {
    EncodePdfOfPng(png, {}, "z.pdf");
    FAIL();
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("z.pdf"), std::string::npos);
  }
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
