#include "core/sag_grid.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cmath>
#include <fstream>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc {
namespace {

SagGrid Plane(double a, double b, int columns = 5, int rows = 4) {
  SagGrid g;
  g.columns = columns;
  g.rows = rows;
  g.width_mm = 8.0;
  g.height_mm = 6.0;
  g.eye = "L";
  g.surface = "B";
  g.z_mm.resize(static_cast<size_t>(columns * rows));
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < columns; ++c) g.At(c, r) = a * g.X(c) + b * g.Y(r);
  return g;
}

std::string Errors(const std::string& text) {
  try {
    ParseSagGrid(text, "lab.sdf");
  } catch (const InvalidInputError& e) {
    return e.what();
  }
  return "";
}

// The conventions: columns from -x to +x, the first ZZ record at +y, values = design z.
TEST(SagGrid, TiltedPlaneLandsInTheStatedRowsAndColumns) {
  const SagGrid g = Plane(0.01, 0.1);  // z = 0.01 x + 0.1 y
  const std::string text = FormatSagGrid(g);
  EXPECT_EQ(text.substr(0, text.find('\r')), "SURFMT=1;L;B;5;4;8.000000;6.000000");
  // Line 2 is the first row: y = +3, x = -4 .. 4 in steps of 2.
  const size_t a = text.find("ZZ=");
  const std::string first = text.substr(a, text.find('\r', a) - a);
  EXPECT_EQ(first, "ZZ=0.260000;0.280000;0.300000;0.320000;0.340000");
  const size_t last = text.rfind("ZZ=");
  EXPECT_EQ(text.substr(last, text.find('\r', last) - last),
            "ZZ=-0.340000;-0.320000;-0.300000;-0.280000;-0.260000");
  EXPECT_DOUBLE_EQ(g.X(0), -4.0);
  EXPECT_DOUBLE_EQ(g.X(4), 4.0);
  EXPECT_DOUBLE_EQ(g.Y(0), 3.0);
  EXPECT_DOUBLE_EQ(g.Y(3), -3.0);
}

TEST(SagGrid, RoundTripIsExactToThePrintedPrecision) {
  SagGrid g = Plane(0.0123456789, -0.0987654321, 7, 6);
  g.At(0, 0) = std::nan("");
  g.At(6, 5) = std::nan("");
  const auto path = testing::ScratchDir() / "grid.sdf";
  WriteSagGrid(g, path);
  const SagGrid back = ReadSagGrid(path);
  EXPECT_EQ(back.columns, 7);
  EXPECT_EQ(back.rows, 6);
  EXPECT_EQ(back.eye, "L");
  EXPECT_EQ(back.surface, "B");
  EXPECT_DOUBLE_EQ(back.width_mm, 8.0);
  EXPECT_EQ(back.KnownCount(), 40u);
  for (size_t i = 0; i < g.z_mm.size(); ++i) {
    if (std::isnan(g.z_mm[i])) {
      EXPECT_TRUE(std::isnan(back.z_mm[i]));
      continue;
    }
    EXPECT_LE(std::abs(back.z_mm[i] - g.z_mm[i]), 0.5e-6 + 1e-15);
  }
  // Written again, the file is byte-identical.
  EXPECT_EQ(FormatSagGrid(back), FormatSagGrid(g));
  std::ifstream in(path, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(bytes.find("ZZ=?;"), std::string::npos);
  EXPECT_NE(bytes.find(";?\r\n"), std::string::npos);
}

TEST(SagGrid, ReaderAcceptsBomLfAndOtherRecords) {
  const SagGrid g = ParseSagGrid(
      "\xEF\xBB\xBFJOB=42\nSURFMT=1;R;F;2;2;1;1;extra\nZZ=0;1\nDZX=0;0\nZZ= ? ; -2.5\n\n", "x.sdf");
  EXPECT_EQ(g.columns, 2);
  EXPECT_TRUE(std::isnan(g.At(0, 1)));
  EXPECT_DOUBLE_EQ(g.At(1, 1), -2.5);
  EXPECT_DOUBLE_EQ(g.At(1, 0), 1.0);
}

TEST(SagGrid, StrictReaderNamesFileAndLine) {
  EXPECT_EQ(Errors("ZZ=1;2\n"), "lab.sdf:1: a ZZ record before the SURFMT record");
  EXPECT_EQ(Errors("SURFMT=1;R;F;2;2;1;1\nZZ=1;2\nSURFMT=1;R;F;2;2;1;1\n"),
            "lab.sdf:3: a second SURFMT record (the first is on line 1)");
  EXPECT_EQ(Errors("SURFMT=1;R;F;2;2;1;1\nZZ=1;2;3\n"),
            "lab.sdf:2: ZZ record with 3 values, SURFMT declares 2 columns");
  EXPECT_EQ(Errors("SURFMT=1;R;F;2;2;1;1\nZZ=1;2\n"),
            "lab.sdf:2: 1 ZZ records, SURFMT declares 2 rows");
  EXPECT_EQ(Errors("SURFMT=1;R;F;2;2;1;1\nZZ=1;2\nZZ=1;2\nZZ=1;2\n"),
            "lab.sdf:4: more ZZ records than the 2 rows SURFMT declares");
  EXPECT_EQ(Errors("SURFMT=1;R;F;2;2;1;1\nZZ=1;x\nZZ=1;2\n"),
            "lab.sdf:2: value 2 'x' is neither a number nor '?'");
  EXPECT_EQ(
      Errors("SURFMT=2;R;F;2;2;1;1\n"),
      "lab.sdf:1: SURFMT format '2' is not supported (lensqc reads format 1: sag values in ZZ "
      "records)");
  EXPECT_EQ(Errors("SURFMT=1;X;F;2;2;1;1\n"), "lab.sdf:1: SURFMT: eye must be R or L, got 'X'");
  EXPECT_EQ(
      Errors("SURFMT=1;R;F;2;2;1\n"),
      "lab.sdf:1: SURFMT needs 7 fields (format;eye;surface;columns;rows;width;height), got 6");
  EXPECT_EQ(
      Errors("SURFMT=1;R;F;1;2;1;1\n"),
      "lab.sdf:1: SURFMT grid 1 x 2: expected 2 to 100000 nodes each way, at most 5e7 in all");
  EXPECT_EQ(Errors("hello\n"), "lab.sdf:1: not a LABEL=value record: 'hello'");
  EXPECT_EQ(Errors(""), "lab.sdf: no SURFMT record (not a DCS surface file)");
  EXPECT_EQ(Errors("SURFMT=1;R;F;2;2;0;1\n"),
            "lab.sdf:1: SURFMT: grid width and height must be positive, got 0 x 1 mm");
  EXPECT_THROW(ReadSagGrid(testing::ScratchDir() / "missing.sdf"), IoError);
  // A grid in micrometres (issue 27: it was reported as a design too large to tessellate, or as
  // a measurement in the wrong unit, after a minute's work).
  EXPECT_EQ(Errors("SURFMT=1;R;F;2;2;72000;72000\nZZ=1;2\nZZ=1;2\n"),
            "lab.sdf:1: SURFMT grid 72000 x 72000 mm, more than the 1000 mm a lens blank can be: "
            "DCS sag grids are in mm (is this file in micrometres?)");
  EXPECT_EQ(Errors("SURFMT=1;R;F;2;2;1000;1000\nZZ=1;2\nZZ=1;2\n"), "");
}

// Only regular files are read (a named pipe blocked the reader forever), and none larger than a
// sag grid file may be.
TEST(SagGrid, ReadsOnlyRegularFiles) {
  const auto fifo = testing::ScratchDir() / "grid-fifo.sdf";
  std::filesystem::remove(fifo);
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  try {
    ReadSagGrid(fifo);
    ADD_FAILURE() << "a named pipe was read";
  } catch (const IoError& e) {
    EXPECT_EQ(std::string(e.what()),
              fifo.string() + ": is not a regular file (a named pipe, a device or a socket); "
                              "lensqc reads only files");
  }
  EXPECT_THROW(ReadSagGrid("/dev/zero"), IoError);
}

}  // namespace
}  // namespace lensqc
