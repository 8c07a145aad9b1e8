// PNG files written by EncodePng and read through libpng: a known pattern written in either channel order and from a region of
// a larger image comes back pixel for pixel; bad images and files are refused with the file named.
#include "reports/png.h"

#include <gtest/gtest.h>

#include <fstream>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc::reports {
namespace {

// A pattern whose every pixel differs from its neighbours in all three channels.

TEST(Png, RgbRowsComeBackExactly) {
  const int w = 37, h = 23;
  std::vector<uint8_t> rgb(static_cast<size_t>(w) * h * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        rgb[(static_cast<size_t>(y) * w + x) * 3 + c] = testing::PatternByte(x, y, c);
  const auto path = testing::ScratchDir() / "rgb.png";
  WritePngFile(PixelRows{rgb.data(), w, h, static_cast<size_t>(w) * 3, ChannelOrder::kRgb}, path);
  const PngImage back = ReadPngFile(path);
  ASSERT_EQ(back.width, w);
  ASSERT_EQ(back.height, h);
  EXPECT_EQ(back.rgb, rgb);
}

// A page-like image taller than one band (128 rows are deflated per band, in parallel): libpng
// reads the one zlib stream back exactly, in either channel order, and flat colour compresses.
TEST(Png, ManyBandsMakeOneStreamThatComesBackExactly) {
  const int w = 301, h = 1000;
  std::vector<uint8_t> rgb(static_cast<size_t>(w) * h * 3), bgr(rgb.size());
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        const size_t i = (static_cast<size_t>(y) * w + x) * 3;
        rgb[i + c] = (y / 50 + x / 60) % 3 ? static_cast<uint8_t>(40 * c + 7)
                                           : testing::PatternByte(x, y, c);
        bgr[i + 2 - c] = rgb[i + c];
      }
  const std::string a = EncodePng(PixelRows{rgb.data(), w, h, size_t(w) * 3, ChannelOrder::kRgb}, "a");
  const std::string b = EncodePng(PixelRows{bgr.data(), w, h, size_t(w) * 3, ChannelOrder::kBgr}, "b");
  EXPECT_EQ(a, b);
  EXPECT_LT(a.size(), rgb.size() / 2);
  const auto path = testing::ScratchDir() / "bands.png";
  {
    std::ofstream(path, std::ios::binary) << a;
  }
  const PngImage back = ReadPngFile(path);
  ASSERT_EQ(back.width, w);
  ASSERT_EQ(back.height, h);
  EXPECT_EQ(back.rgb, rgb);
}

TEST(Png, BgrRegionOfALargerImageIsWrittenAsRgb) {
  // A 10x6 window at (5, 3) of a 40-pixel-wide BGR image, rows 40 * 3 + 8 bytes apart.
  const int full_w = 40, full_h = 12, stride = full_w * 3 + 8;
  std::vector<uint8_t> bgr(static_cast<size_t>(stride) * full_h, 0);
  for (int y = 0; y < full_h; ++y)
    for (int x = 0; x < full_w; ++x)
      for (int c = 0; c < 3; ++c)
        bgr[static_cast<size_t>(y) * stride + x * 3 + (2 - c)] = testing::PatternByte(x, y, c);
  const uint8_t* origin = bgr.data() + 3 * stride + 5 * 3;
  const std::string bytes =
      EncodePng(PixelRows{origin, 10, 6, static_cast<size_t>(stride), ChannelOrder::kBgr}, "window");
  EXPECT_EQ(bytes.substr(1, 3), "PNG");
  const auto path = testing::ScratchDir() / "window.png";
  std::ofstream(path, std::ios::binary) << bytes;
  const PngImage back = ReadPngFile(path);
  ASSERT_EQ(back.width, 10);
  ASSERT_EQ(back.height, 6);
  for (int y = 0; y < 6; ++y)
    for (int x = 0; x < 10; ++x)
      for (int c = 0; c < 3; ++c)
        ASSERT_EQ(back.At(x, y)[c], testing::PatternByte(x + 5, y + 3, c)) << x << "," << y;
}

TEST(Png, InconsistentRowsAreRefused) {
  std::vector<uint8_t> rgb(12, 0);
  EXPECT_THROW(EncodePng(PixelRows{rgb.data(), 2, 2, 5, ChannelOrder::kRgb}, "x"), InvalidInputError);
  EXPECT_THROW(EncodePng(PixelRows{rgb.data(), 0, 2, 6, ChannelOrder::kRgb}, "x"), InvalidInputError);
  EXPECT_THROW(EncodePng(PixelRows{nullptr, 2, 2, 6, ChannelOrder::kRgb}, "x"), InvalidInputError);
}

TEST(Png, MissingTruncatedAndForeignFilesAreIoErrorsNamingTheFile) {
  const auto dir = testing::ScratchDir();
  EXPECT_THROW(ReadPngFile(dir / "absent.png"), IoError);
  std::ofstream(dir / "text.png") << "not a png at all";
  try {
    ReadPngFile(dir / "text.png");
    FAIL() << "a text file was read as PNG";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("text.png"), std::string::npos) << e.what();
  }
  std::vector<uint8_t> rgb(64 * 64 * 3, 200);
  const std::string bytes = EncodePng(PixelRows{rgb.data(), 64, 64, 64 * 3, ChannelOrder::kRgb}, "x");
  std::ofstream(dir / "cut.png", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  EXPECT_THROW(ReadPngFile(dir / "cut.png"), IoError);
}

}  // namespace
}  // namespace lensqc::reports
