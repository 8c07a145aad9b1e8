#include "metrology/point_set_io.h"

#include <gtest/gtest.h>

#include <random>
#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>

#include "core/errors.h"
#include "core/log.h"
#include "core/neighbor_index.h"
#include "core/text_lines.h"
#include "core/text.h"
#include "core/timer.h"
#include "metrology/point_file_settings.h"
#include "test_util.h"

namespace lensqc::metrology {
namespace {

namespace fs = std::filesystem;

fs::path WriteText(const fs::path& dir, const std::string& name, const std::string& text) {
  const fs::path path = dir / name;
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// The message of the InvalidInputError that reading `path` throws ("" if none).
std::string ReadError(const fs::path& path, const PointSetReadOptions& options = {}) {
  try {
    ReadPointSet(path, options);
  } catch (const InvalidInputError& e) {
    return e.what();
  }
  return "";
}

// A 5 x 5 raster at 1 mm, z = 0: a well-behaved little point set.
std::string RasterXyz(int n = 5, double step = 1.0) {
  std::string s;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) s += Str(i * step, " ", j * step, " ", 0.01 * i * j, "\n");
  return s;
}

TEST(PointSetIo, ReadsXyzWithCommentsBlankLinesAndExtraColumns) {
  const fs::path dir = testing::ScratchDir();
  const fs::path path = WriteText(dir, "a.xyz",
                                  "# header comment\n\n1 10.5 -2 3 0.1\n  2\t11 -2.5 3.5 0.2\r\n"
                                  "# mid comment\n3 12 -3 4 0.3\n");
  PointSetReadOptions options;
  options.xyz_columns = {1, 2, 3};  // column 0 is the point number
  options.check_units = false;
  PointSetReport report;
  const PointSet set = ReadPointSet(path, options, &report);
  ASSERT_EQ(set.size(), 3u);
  EXPECT_EQ(set.points[1], Vec3(11, -2.5, 3.5));
  EXPECT_EQ(set.source_lines, (std::vector<long>{3, 4, 6}));
  EXPECT_EQ(report.format, PointFormat::kXyz);
  EXPECT_EQ(report.lines_skipped, 3);
  EXPECT_EQ(set.source_path, path.string());
}

TEST(PointSetIo, NonNumericFieldNamesLineAndField) {
  const fs::path dir = testing::ScratchDir();
  const fs::path path = WriteText(dir, "a.txt", "# c\n1 2 3\n4 5 6\n7 x8 9\n");
  const std::string msg = ReadError(path);
  EXPECT_NE(msg.find(path.string() + ":4: field 2 ('x8') is not a number"), std::string::npos)
      << msg;
}

TEST(PointSetIo, WrongColumnCountIsAnError) {
  const fs::path dir = testing::ScratchDir();
  EXPECT_NE(
      ReadError(WriteText(dir, "a.xyz", "1 2 3\n4 5 6\n7 8\n")).find(":3: expected 3 columns"),
      std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "b.xyz", "1 2\n")).find(":1: expected at least 3 columns"),
            std::string::npos);
  PointSetReadOptions options;
  options.xyz_columns = {0, 1, 4};
  EXPECT_NE(ReadError(WriteText(dir, "c.xyz", "1 2 3 4\n"), options).find("at least 5 columns"),
            std::string::npos);
}

TEST(PointSetIo, NanAndInfinityAreErrors) {
  const fs::path dir = testing::ScratchDir();
  EXPECT_NE(ReadError(WriteText(dir, "a.xyz", "1 2 3\n1 nan 3\n4 5 6\n"))
                .find(":2: field 2 ('nan') is not a finite number"),
            std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "b.xyz", "1 2 3\n4 5 6\n1 2 -inf\n")).find(":3: field 3"),
            std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "c.xyz", "1 2 3\n4 5 6\n1 2 1e999\n")).find("not a finite"),
            std::string::npos);
}

TEST(PointSetIo, TooFewEmptyAndCommentOnlyFiles) {
  const fs::path dir = testing::ScratchDir();
  EXPECT_NE(ReadError(WriteText(dir, "a.xyz", "1 2 3\n4 5 6\n")).find("only 2 points, at least 3"),
            std::string::npos);
  PointSetReadOptions options;
  options.min_points = 10;
  EXPECT_NE(ReadError(WriteText(dir, "b.xyz", RasterXyz(3)), options).find("only 9 points"),
            std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "empty.xyz", "")).find("empty file"), std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "comments.xyz", "# a\n\n# b\n")).find("no points"),
            std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "empty.csv", "")).find("no CSV header"), std::string::npos);
}

TEST(PointSetIo, MissingFileAndDirectoryAreIoErrors) {
  const fs::path dir = testing::ScratchDir();
  EXPECT_THROW(ReadPointSet(dir / "missing.xyz"), IoError);
  fs::create_directories(dir / "folder.xyz");
  EXPECT_THROW(ReadPointSet(dir / "folder.xyz"), IoError);
  const fs::path dat = WriteText(dir, "a.dat", "1 2 3\n4 5 6\n7 8 10\n");
  EXPECT_THROW(ReadPointSet(dat), InvalidInputError);  // unknown extension
  PointSetReadOptions options;
  options.format = PointFormat::kXyz;  // chosen explicitly
  options.check_units = false;
  EXPECT_EQ(ReadPointSet(dat, options).size(), 3u);
}

TEST(PointSetIo, OptionsAreValidated) {
  PointSetReadOptions options;
  options.xyz_columns = {0, 0, 1};
  EXPECT_THROW(options.Validate(), InvalidInputError);
  options = {};
  options.min_points = 2;
  EXPECT_THROW(options.Validate(), InvalidInputError);
  options = {};
  options.far_factor = 1.0;
  EXPECT_THROW(options.Validate(), InvalidInputError);
  EXPECT_EQ(ParseLengthUnit("UM"), LengthUnit::kMicrometre);
  EXPECT_EQ(ParseLengthUnit("m"), LengthUnit::kMetre);
  EXPECT_THROW(ParseLengthUnit("inch"), InvalidInputError);
}

TEST(PointSetIo, CsvColumnsByNameInAnyOrderAndCase) {
  const fs::path dir = testing::ScratchDir();
  const fs::path path =
      WriteText(dir, "a.csv", "# exported\nId,Z,\"X\",y\n1,3.5,1,2\n2,4.5,2,3\n3,5.5,3,4.25\n");
  PointSetReadOptions options;
  options.check_units = false;
  const PointSet set = ReadPointSet(path, options);
  ASSERT_EQ(set.size(), 3u);
  EXPECT_EQ(set.points[2], Vec3(3, 4.25, 5.5));
  EXPECT_EQ(set.source_lines.front(), 3);
  // Semicolons with decimal commas, columns chosen by option.
  const fs::path semi = WriteText(dir, "b.csv", "px;py;pz\n1,5;2;3\n4;5,25;6\n7;8;9,75\n");
  options.csv_columns = {"PX", "py", "pz"};
  const PointSet s2 = ReadPointSet(semi, options);
  EXPECT_EQ(s2.points[0], Vec3(1.5, 2, 3));
  EXPECT_EQ(s2.points[2], Vec3(7, 8, 9.75));
}

TEST(PointSetIo, CsvErrors) {
  const fs::path dir = testing::ScratchDir();
  const std::string missing = ReadError(WriteText(dir, "a.csv", "x,y,w\n1,2,3\n"));
  EXPECT_NE(missing.find(":1: CSV header has no column 'z' (columns: x, y, w)"), std::string::npos)
      << missing;
  EXPECT_NE(ReadError(WriteText(dir, "b.csv", "x,y,z\n1,2,3\n1,2\n")).find(":3: expected 3 fields"),
            std::string::npos);
  EXPECT_NE(
      ReadError(WriteText(dir, "c.csv", "x,y,z\n1,2,3\n1,2,3\n1,abc,3\n")).find(":4: field 2"),
      std::string::npos);
}

// PLY writer for tests: vertices with x y z (double) and optional nx ny nz (float), an extra
// uchar property, a preceding "camera" element and a face list, in any encoding.
std::string MakePly(const std::vector<Vec3>& points, const std::string& format, bool normals) {
  std::string h =
      "ply\nformat " + format + " 1.0\ncomment test\nelement camera 1\nproperty float f\n" +
      "property list uchar int ids\n" + Str("element vertex ", points.size(), "\n") +
      "property double x\nproperty uchar quality\nproperty double y\nproperty double z\n";
  if (normals) h += "property float nx\nproperty float ny\nproperty float nz\n";
  h += "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  if (format == "ascii") {
    h += "2.5 3 7 8 9\n";
    for (const Vec3& p : points) {
      h += Str(p.x(), " 7 ", p.y(), " ", p.z());
      if (normals) h += " 0 0 2";
      h += "\n";
    }
    h += "3 0 1 2\n";
    return h;
  }
  const bool big = format == "binary_big_endian";
  auto put = [&](const void* data, size_t size) {
    std::string bytes(static_cast<const char*>(data), size);
    if (big) std::reverse(bytes.begin(), bytes.end());
    h += bytes;
  };
  const float f = 2.5f;
  put(&f, 4);
  const uint8_t three = 3;
  put(&three, 1);
  for (int32_t id : {7, 8, 9}) put(&id, 4);
  for (const Vec3& p : points) {
    put(&p.x(), 8);
    const uint8_t q = 7;
    put(&q, 1);
    put(&p.y(), 8);
    put(&p.z(), 8);
    if (normals)
      for (float c : {0.f, 0.f, 2.f}) put(&c, 4);
  }
  put(&three, 1);
  for (int32_t id : {0, 1, 2}) put(&id, 4);
  return h;
}

TEST(PointSetIo, PlyAllEncodingsWithNormalsAndSkippedElements) {
  const fs::path dir = testing::ScratchDir();
  std::vector<Vec3> pts;
  for (int i = 0; i < 12; ++i) pts.emplace_back(1.25 * i, 0.5 * (i % 4), 0.1 * i * i);
  PointSetReadOptions options;
  options.check_units = false;
  for (const std::string format : {"ascii", "binary_little_endian", "binary_big_endian"}) {
    SCOPED_TRACE(format);
    const PointSet set =
        ReadPointSet(WriteText(dir, format + ".ply", MakePly(pts, format, true)), options);
    ASSERT_EQ(set.size(), pts.size());
    for (size_t i = 0; i < pts.size(); ++i) EXPECT_LT((set.points[i] - pts[i]).norm(), 1e-12);
    ASSERT_EQ(set.normals.size(), pts.size());
    EXPECT_EQ(set.normals[3], Vec3(0, 0, 1));  // normalised
    EXPECT_EQ(set.source_lines[0], format == "ascii" ? 19 : 1);
    const PointSet plain =
        ReadPointSet(WriteText(dir, format + "2.ply", MakePly(pts, format, false)), options);
    EXPECT_TRUE(plain.normals.empty());
  }
}

TEST(PointSetIo, PlyTruncatedAndGarbage) {
  const fs::path dir = testing::ScratchDir();
  std::vector<Vec3> pts(10, Vec3::Zero());
  for (int i = 0; i < 10; ++i) pts[i] = Vec3(i, i * i, 1);
  std::string bin = MakePly(pts, "binary_little_endian", false);
  bin.resize(bin.size() - 60);  // cut into the vertices
  EXPECT_NE(ReadError(WriteText(dir, "t.ply", bin)).find("truncated: vertex record"),
            std::string::npos);
  std::string ascii = MakePly(pts, "ascii", false);
  ascii.resize(ascii.find("\n7 7 49 1\n") + 1);  // records 8.. missing
  EXPECT_NE(ReadError(WriteText(dir, "a.ply", ascii)).find("truncated"), std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "g.ply", "garbage\x01\x02\n")).find("not a PLY file"),
            std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "h.ply", "ply\nformat ascii 1.0\nelement vertex 3\n"))
                .find("end_header"),
            std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "n.ply",
                                "ply\nformat ascii 1.0\nelement vertex 1\n"
                                "property float x\nproperty float y\nend_header\n1 2\n"))
                .find("lacks x, y or z"),
            std::string::npos);
  EXPECT_NE(ReadError(WriteText(dir, "v.ply",
                                "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                                "property float y\nproperty float z\nend_header\n"
                                "1 2 3\n4 5 6\n7 8 nan\n"))
                .find(":10: field 3 ('nan') is not a finite number"),
            std::string::npos);
}

// Spreadsheet programs write a UTF-8 byte-order mark; old Mac and some instrument software end
// lines with a lone CR. Neither may reach a field or a message, in any of the text formats.
TEST(PointSetIo, ByteOrderMarkAndLoneCrLineEndsInEveryTextFormat) {
  const fs::path dir = testing::ScratchDir();
  PointSetReadOptions options;
  options.check_units = false;
  const std::string bom = "\xEF\xBB\xBF";
  for (const std::string& eol : {std::string("\n"), std::string("\r\n"), std::string("\r")}) {
    SCOPED_TRACE("line end " + std::to_string(eol.size()) + (eol == "\r" ? " CR" : ""));
    const std::string xyz = bom + "1 2 3" + eol + "4 5 6" + eol + "7 8 10" + eol;
    PointSet set = ReadPointSet(WriteText(dir, "b.xyz", xyz), options);
    ASSERT_EQ(set.size(), 3u);
    EXPECT_EQ(set.points[0], Vec3(1, 2, 3));
    EXPECT_EQ(set.source_lines, (std::vector<long>{1, 2, 3}));
    const std::string csv = bom + "x,y,z" + eol + "1,2,3" + eol + "4,5,6" + eol + "7,8,10" + eol;
    set = ReadPointSet(WriteText(dir, "b.csv", csv), options);
    ASSERT_EQ(set.size(), 3u);
    EXPECT_EQ(set.points[2], Vec3(7, 8, 10));
    const std::string ply = bom + "ply" + eol + "format ascii 1.0" + eol + "element vertex 3" + eol +
                            "property float x" + eol + "property float y" + eol +
                            "property float z" + eol + "end_header" + eol + "1 2 3" + eol +
                            "4 5 6" + eol + "7 8 10" + eol;
    set = ReadPointSet(WriteText(dir, "b.ply", ply), options);
    ASSERT_EQ(set.size(), 3u);
    EXPECT_EQ(set.points[1], Vec3(4, 5, 6));
    EXPECT_EQ(set.source_lines, (std::vector<long>{8, 9, 10}));
  }
  // The error of a bad field after a BOM shows the field, not an invisible character.
  const std::string msg = ReadError(WriteText(dir, "bad.xyz", bom + "1 2 x\n"));
  EXPECT_NE(msg.find(":1: field 3 ('x') is not a number"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("\xEF"), std::string::npos);
}

TEST(PointSetIo, CsvColumnNamedTwiceIsAnError) {
  const fs::path dir = testing::ScratchDir();
  const fs::path path = WriteText(dir, "d.csv", "x,y,z,X\n1,2,3,4\n4,5,6,7\n7,8,9,1\n");
  EXPECT_NE(ReadError(path).find(":1: CSV column 'X' appears twice (columns 1 and 4)"),
            std::string::npos)
      << ReadError(path);
}

TEST(PointSetIo, UnknownExtensionNamesTheExtensionsThatWork) {
  const fs::path dir = testing::ScratchDir();
  const std::string msg = ReadError(WriteText(dir, "m.dat", "1 2 3\n"));
  EXPECT_NE(msg.find("name it .xyz, .txt, .asc, .csv or .ply"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("choose the format"), std::string::npos);
}

TEST(PointSetIo, UnitsScaleAndMixUpWarns) {
  const fs::path dir = testing::ScratchDir();
  // A 40 mm raster written in micrometres.
  std::string um;
  for (int j = 0; j <= 4; ++j)
    for (int i = 0; i <= 4; ++i) um += Str(i * 10000, " ", j * 10000, " ", 5 * i, "\n");
  const fs::path path = WriteText(dir, "um.xyz", um);
  PointSetReport report;
  const PointSet as_mm = ReadPointSet(path, {}, &report);
  EXPECT_TRUE(report.unit_suspect);  // 40000 "mm" across
  ASSERT_FALSE(report.warnings.empty());
  EXPECT_NE(report.warnings[0].find("check the length unit"), std::string::npos);
  PointSetReadOptions options;
  options.unit = LengthUnit::kMicrometre;
  const PointSet set = ReadPointSet(path, options, &report);
  EXPECT_FALSE(report.unit_suspect);
  EXPECT_DOUBLE_EQ(report.extent_mm, 40.0);
  EXPECT_LT((set.points.back() - Vec3(40, 40, 0.02)).norm(), 1e-12);
  // The same raster in metres read as mm is 0.04 mm across: too small.
  std::string m;
  for (int j = 0; j <= 4; ++j)
    for (int i = 0; i <= 4; ++i) m += Str(i * 0.01, " ", j * 0.01, " 0\n");
  ReadPointSet(WriteText(dir, "m.xyz", m), {}, &report);
  EXPECT_TRUE(report.unit_suspect);
  options.unit = LengthUnit::kMetre;
  ReadPointSet(WriteText(dir, "m.xyz", m), options, &report);
  EXPECT_FALSE(report.unit_suspect);
  EXPECT_NEAR(report.extent_mm, 40.0, 1e-9);
}

TEST(PointSetIo, DuplicatesAndFarPointsAreReportedNotDropped) {
  const fs::path dir = testing::ScratchDir();
  std::string text = "# raster with a repeated reading and a stray point\n";
  for (int j = 0; j < 21; ++j)
    for (int i = 0; i < 21; ++i) text += Str(i, " ", j, " 0\n");  // lines 2..442
  text += "3 0 0\n";       // line 443 repeats line 5 (i = 3, j = 0)
  text += "10 10 35\n";    // line 444: 35 mm above the raster
  text += "10 10 1e-7\n";  // line 445: 0.1 nm from line 2 + 10*21 + 10 = 222: a duplicate
  const fs::path path = WriteText(dir, "d.xyz", text);
  PointSetReport report;
  const PointSet set = ReadPointSet(path, {}, &report);
  EXPECT_EQ(set.size(), 21u * 21u + 3u);  // nothing dropped
  EXPECT_EQ(report.duplicate_lines, (std::vector<long>{443, 445}));
  EXPECT_EQ(report.duplicate_of_lines, (std::vector<long>{5, 222}));
  EXPECT_EQ(report.duplicate_indices, (std::vector<size_t>{441, 443}));
  EXPECT_EQ(report.far_lines, (std::vector<long>{444}));
  EXPECT_NEAR(report.median_spacing_mm, 1.0, 1e-12);
  EXPECT_EQ(report.warnings.size(), 2u);
}

// Issue 27: the duplicate search was quadratic in the copies of one position (10 k identical
// points 1.0 s, 40 k 15.1 s, 3 million killed at 300 s). Now linear, and more than
// max_points_per_position copies are refused naming the line.
TEST(PointSetIo, ManyCopiesOfOnePositionAreRefusedQuickly) {
  PointSet set;
  set.source_path = "same.xyz";
  for (int i = 0; i < 300000; ++i) {
    set.points.emplace_back(1.5, -2.0, 3.25);
    set.source_lines.push_back(i + 2);
  }
  PointSetReadOptions options;
  options.check_units = false;
  PointSetReport report;
  const Timer timer;
  try {
    CheckPointSet(set, options, &report);
    ADD_FAILURE() << "300000 copies accepted";
  } catch (const InvalidInputError& e) {
    EXPECT_EQ(std::string(e.what()),
              "same.xyz:2: 300000 of the 300000 points lie at this line's position (within 1e-06 "
              "mm), more than the 1000 one position may have: a stuck probe or a file written in "
              "a loop, not a measurement");
  }
  EXPECT_LT(timer.Seconds(), 2.0);  // 0.03 s here; 300 k copies took minutes before
  // Up to the limit they are read and reported: 1000 copies of 30 positions, found as fast.
  set.points.clear();
  set.source_lines.clear();
  for (int i = 0; i < 30000; ++i) set.points.emplace_back(i % 29, 0.0, 0.0);  // 1034 or 1035 each
  const Timer timer2;
  EXPECT_THROW(CheckPointSet(set, options, &report), InvalidInputError);
  set.points.clear();
  for (int i = 0; i < 30000; ++i) set.points.emplace_back(i % 30, i % 31, 0.0);  // 930 positions
  CheckPointSet(set, options, &report);
  EXPECT_EQ(report.duplicate_indices.size(), 30000u - 930u);
  EXPECT_LT(timer2.Seconds(), 2.0);
}

// Copies are within the tolerance of the earliest point they repeat, also across a cell border
// of the hash grid, and points just beyond it are not copies.
TEST(PointSetIo, DuplicatesAcrossCellBorders) {
  PointSet set;
  const double t = 1e-6;
  set.points = {Vec3(0.0, 0.0, 0.0),    Vec3(-0.9 * t, 0, 0),       Vec3(0.9 * t, 0, 0),
                Vec3(0, 0.6 * t, -0.6 * t), Vec3(2.5 * t, 0, 0),     Vec3(10.0, 10.0, 10.0),
                Vec3(10.0, 10.0, 10.0 + 1.1 * t), Vec3(-5.0, 3.0, 1.0), Vec3(-5.0, 3.0, 1.0)};
  PointSetReadOptions options;
  options.check_units = false;
  PointSetReport report;
  CheckPointSet(set, options, &report);
  EXPECT_EQ(report.duplicate_indices, (std::vector<size_t>{1, 2, 3, 8}));
  EXPECT_EQ(report.duplicate_of_lines, (std::vector<long>{1, 1, 1, 8}));
  options.duplicate_tolerance_mm = 0;  // exact copies only
  CheckPointSet(set, options, &report);
  EXPECT_EQ(report.duplicate_indices, (std::vector<size_t>{8}));
}

// A file of several pieces (a scanner's size: parsed on all cores) with comments, blank lines,
// CRLF and lone CR line ends: every point and its line number as a reading line by line gives
// them; a bad line in a later piece, and two bad lines in different pieces, name the first.
TEST(PointSetIo, ALargeFileIsReadInPiecesAsLineByLine) {
  const fs::path dir = testing::ScratchDir();
  std::string text = "# scanner export\n";
  std::vector<Vec3> expected;
  std::vector<long> expected_lines;
  long line = 1;
  for (int i = 0; i < 400000; ++i) {
    const char* end = i % 7 == 3 ? "\r\n" : i % 11 == 5 ? "\r" : "\n";
    if (i % 1000 == 17) text += "# a comment\n", ++line;
    if (i % 5000 == 9) text += " \n", ++line;  // blank (a space: never a CRLF after a lone CR)
    const Vec3 p(0.001 * (i % 731), 0.002 * (i / 731), 1e-4 * i);
    text += Str(p.x(), " ", p.y(), " ", p.z(), end);
    expected.push_back(p);
    expected_lines.push_back(++line);
  }
  ASSERT_GT(text.size(), size_t{4} << 20);  // two pieces or more on two cores or more
  PointSetReadOptions options;
  options.check_units = false;
  const PointSet set = ReadPointSet(WriteText(dir, "big.xyz", text), options);
  ASSERT_EQ(set.size(), expected.size());
  const auto first_difference = std::mismatch(set.source_lines.begin(), set.source_lines.end(),
                                               expected_lines.begin());
  EXPECT_TRUE(first_difference.first == set.source_lines.end())
      << "point " << first_difference.first - set.source_lines.begin() << ": line "
      << *first_difference.first << ", expected " << *first_difference.second;
  for (size_t i = 0; i < expected.size(); i += 997)
    EXPECT_LT((set.points[i] - expected[i]).norm(), 1e-9) << i;  // as written with Str
  EXPECT_LT((set.points.back() - expected.back()).norm(), 1e-9);
  // Bad lines: one near the end; then one more near the start, which is the one named.
  const size_t late = text.rfind("\n", text.size() - 1000) + 1;
  std::string bad = text;
  bad.insert(late, "1 2 x\n");
  const auto message = [&](const std::string& t) {
    try {
      ReadPointSet(WriteText(dir, "bad.xyz", t), options);
    } catch (const InvalidInputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  // Line numbers as TextLines counts them (CRLF one end, a lone CR one).
  const auto line_at = [](const std::string& t, size_t offset) {
    long n = 1;
    for (size_t i = 0; i < offset; ++i)
      n += t[i] == '\n' || (t[i] == '\r' && (i + 1 >= t.size() || t[i + 1] != '\n'));
    return n;
  };
  EXPECT_NE(message(bad).find(Str(":", line_at(bad, late), ":")), std::string::npos) << message(bad);
  const size_t early = bad.find("\n", 5000) + 1;
  bad.insert(early, "1 2 3 4\n");
  EXPECT_NE(message(bad).find(Str(":", line_at(bad, early), ":")), std::string::npos) << message(bad);
}

// An XYZ file is read in windows of whole lines (a buffer reused, not the file held): at every
// window size, down to one byte, the same points, line numbers, counts and first bad line as
// one window, with a BOM, comments, blank lines, CRLF and lone CR ends cut anywhere, a line
// longer than the window, and every byte handed to on_bytes once, in order.
TEST(PointSetIo, XyzWindowsOfAnySizeGiveTheSameReading) {
  const fs::path dir = testing::ScratchDir();
  std::string text = std::string(kUtf8Bom) + "# header comment\r\n\r\n";
  for (int i = 0; i < 300; ++i) {
    const char* end = i % 5 == 1 ? "\r\n" : i % 7 == 2 ? "\r" : "\n";
    if (i % 40 == 3) text += "   # " + std::string(i % 80 == 3 ? 200 : 3, 'c') + "\n";
    text += Str(0.25 * (i % 17), "\t", 0.5 * (i / 17), "  ", 1e-3 * i, " 7", end);
  }
  text += "1.5 2.5 3.5 7";  // no line end at the end of the file
  const fs::path path = WriteText(dir, "w.xyz", text);
  PointSetReadOptions options;
  options.check_units = false;
  PointSetReport whole_report;
  const PointSet whole = ReadPointSet(path, options, &whole_report);
  ASSERT_EQ(whole.size(), 301u);
  EXPECT_EQ(whole.source_lines.back(), 2 + 8 + 300 + 1);  // header, comments, points, last
  for (const size_t window : {size_t{1}, size_t{2}, size_t{3}, size_t{7}, size_t{64}, size_t{1000}}) {
    options.window_bytes = window;
    std::string seen;
    options.on_bytes = [&](std::string_view bytes) { seen += bytes; };
    PointSetReport report;
    const PointSet set = ReadPointSet(path, options, &report);
    EXPECT_EQ(seen, text) << window;
    EXPECT_EQ(set.points, whole.points) << window;
    EXPECT_EQ(set.source_lines, whole.source_lines) << window;
    EXPECT_EQ(report.lines_read, whole_report.lines_read) << window;
    EXPECT_EQ(report.lines_skipped, whole_report.lines_skipped) << window;
  }
  // A BOM is a BOM only at the file's start, and a bad line is named at any window size.
  std::string bad = text;
  bad.insert(bad.find("0.25\t0.5"), std::string(kUtf8Bom));
  const fs::path bad_path = WriteText(dir, "bad.xyz", bad);
  std::string first;
  for (const size_t window : {size_t{64} << 20, size_t{1}, size_t{5}, size_t{100}}) {
    options.window_bytes = window;
    options.on_bytes = nullptr;
    try {
      ReadPointSet(bad_path, options);
      ADD_FAILURE() << "a BOM inside the file was skipped at window " << window;
    } catch (const InvalidInputError& e) {
      if (first.empty()) first = e.what();
      EXPECT_EQ(std::string(e.what()), first) << window;
    }
  }
  EXPECT_NE(first.find("bad.xyz:"), std::string::npos) << first;
}

// Clusters of copies scattered about cell corners at every offset within twice the tolerance:
// the duplicates are the greedy brute-force search's (each point repeats the earliest earlier
// point within the tolerance that repeats none).
TEST(PointSetIo, DuplicatesAreTheBruteForceGreedyAnswer) {
  const double t = 1e-6;
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> off(-2 * t, 2 * t);
  std::uniform_int_distribution<int> corner(-3, 3);
  PointSet set;
  for (int c = 0; c < 300; ++c) {
    const Vec3 centre = 8 * t * Vec3(corner(rng), corner(rng), corner(rng));  // a cell corner
    for (int k = 0; k < 20; ++k) set.points.push_back(centre + Vec3(off(rng), off(rng), off(rng)));
  }
  std::vector<size_t> expected;
  std::vector<long> expected_of;
  std::vector<char> representative(set.size(), 0);
  for (size_t i = 0; i < set.size(); ++i) {
    long of = -1;
    for (size_t r = 0; r < i && of < 0; ++r)
      if (representative[r] && (set.points[r] - set.points[i]).squaredNorm() <= t * t) of = long(r);
    if (of < 0) {
      representative[i] = 1;
    } else {
      expected.push_back(i);
      expected_of.push_back(of + 1);  // lines are 1-based
    }
  }
  ASSERT_GT(expected.size(), 100u);
  PointSetReadOptions options;
  options.check_units = false;
  options.max_points_per_position = 1000;
  PointSetReport report;
  CheckPointSet(set, options, &report);
  EXPECT_EQ(report.duplicate_indices, expected);
  EXPECT_EQ(report.duplicate_of_lines, expected_of);
}

// A scan's size (the column grid's neighbour table names the points to look at): a raster with
// clusters of copies about some of its points, written later in the file, and points just
// beyond the tolerance: the greedy brute-force answer of each cluster (clusters are 0.1 mm apart,
// so no copy is within the tolerance of another cluster's points).
TEST(PointSetIo, DuplicatesOfAScanAreTheBruteForceGreedyAnswer) {
  const double t = 1e-6;
  std::mt19937 rng(5);
  PointSet set;
  for (int j = 0; j < 150; ++j)
    for (int i = 0; i < 150; ++i) set.points.emplace_back(0.1 * i, 0.1 * j, 0.01 * std::sin(i + j));
  std::uniform_int_distribution<size_t> base(0, set.size() - 1);
  std::uniform_int_distribution<int> members(1, 14);
  std::uniform_real_distribution<double> off(-1.5 * t, 1.5 * t);
  std::vector<std::vector<size_t>> clusters;
  for (int c = 0; c < 200; ++c) {
    const size_t b = base(rng);
    if (std::any_of(clusters.begin(), clusters.end(), [&](const auto& k) { return k[0] == b; }))
      continue;
    clusters.push_back({b});
    for (int m = members(rng); m > 0; --m) {
      clusters.back().push_back(set.size());
      set.points.push_back(set.points[b] + Vec3(off(rng), off(rng), off(rng)));
    }
  }
  ASSERT_TRUE(NeighborIndex(set.points).UsesColumnGrid());
  std::vector<std::pair<size_t, long>> expected;  // (index, line of the point it repeats)
  for (const std::vector<size_t>& k : clusters) {
    std::vector<size_t> representatives;
    for (const size_t i : k) {
      long of = -1;
      for (const size_t r : representatives)
        if ((set.points[r] - set.points[i]).squaredNorm() <= t * t) {
          of = long(r);
          break;  // representatives are in index order: the earliest
        }
      if (of < 0) representatives.push_back(i);
      else expected.emplace_back(i, of + 1);
    }
  }
  std::sort(expected.begin(), expected.end());
  ASSERT_GT(expected.size(), 300u);
  PointSetReadOptions options;
  options.check_units = false;
  PointSetReport report;
  CheckPointSet(set, options, &report);
  ASSERT_EQ(report.duplicate_indices.size(), expected.size());
  for (size_t j = 0; j < expected.size(); ++j) {
    EXPECT_EQ(report.duplicate_indices[j], expected[j].first);
    EXPECT_EQ(report.duplicate_of_lines[j], expected[j].second);
  }
  // One position with more copies than allowed is refused on the grid's path too, naming it.
  options.max_points_per_position = 10;
  set.source_path = "scan.xyz";
  ASSERT_TRUE(std::none_of(clusters.begin(), clusters.end(), [](auto& k) { return k[0] == 7; }));
  for (int c = 0; c < 10; ++c) set.points.push_back(set.points[7]);
  ASSERT_TRUE(NeighborIndex(set.points).UsesColumnGrid());
  try {
    CheckPointSet(set, options, &report);
    ADD_FAILURE() << "11 copies accepted";
  } catch (const InvalidInputError& e) {
    const std::string head = Str("scan.xyz:8: 11 of the ", set.size(), " points lie at this");
    EXPECT_EQ(std::string(e.what()).substr(0, head.size()), head) << e.what();
  }
}

// A named pipe blocked the reader forever; a device never ends (issue 27).
TEST(PointSetIo, OnlyRegularFilesAreRead) {
  const fs::path fifo = testing::ScratchDir() / "pipe.xyz";
  fs::remove(fifo);
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  try {
    ReadPointSet(fifo);
    ADD_FAILURE() << "a named pipe was read";
  } catch (const IoError& e) {
    EXPECT_EQ(std::string(e.what()), fifo.string() + ": is not a regular file (a named pipe, a "
                                                     "device or a socket); lensqc reads only files");
  }
  EXPECT_THROW(ReadPointFileSettings(fifo), IoError);
  PointSetReadOptions options;
  options.format = PointFormat::kXyz;
  EXPECT_THROW(ReadPointSet("/dev/zero", options), IoError);
}

TEST(PointSetIo, CleanRasterHasNoFindings) {
  const fs::path dir = testing::ScratchDir();
  PointSetReport report;
  ReadPointSet(WriteText(dir, "r.xyz", RasterXyz(30, 1.0)), {}, &report);
  EXPECT_TRUE(report.duplicate_indices.empty());
  EXPECT_TRUE(report.far_indices.empty());
  EXPECT_TRUE(report.warnings.empty());
  EXPECT_FALSE(report.unit_suspect);
}

TEST(PointSetIo, WriteXyzRoundTripsExactly) {
  const fs::path dir = testing::ScratchDir();
  PointSet set;
  for (int i = 0; i < 50; ++i)
    set.points.emplace_back(std::sqrt(i + 0.1) * 3.1, -i / 7.0, 1e-5 * i);
  WriteXyz(set, dir / "w.xyz", "first line\nsecond line", 17);  // 17 digits: lossless
  const PointSet back = ReadPointSet(dir / "w.xyz");
  ASSERT_EQ(back.size(), set.size());
  for (size_t i = 0; i < set.size(); ++i) EXPECT_EQ(back.points[i], set.points[i]);
  EXPECT_EQ(back.source_lines[0], 4);  // after three comment lines
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()),
            1);  // no temp left
}

}  // namespace
}  // namespace lensqc::metrology
