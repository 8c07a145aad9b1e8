// Issue 31: deviations.ply holds what deviations.csv holds. A check result with known per-point
// values (outliers, points off the design, undetermined powers, a point without a source line) is
// written both ways; the PLY is read back with the project's PLY header parser and point reader
// and compared, column by column, with the CSV.
#include "qc/check/deviations_file.h"
#include "qc/check/memory_estimate.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "core/errors.h"
#include "metrology/ply_header.h"
#include "metrology/point_set_io.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

using testing::ReadText;
using testing::Rng;
using testing::ScratchDir;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// n points on a spiral with deviations, powers and flags drawn from a fixed seed.
CheckResult KnownResult(size_t n) {
  CheckResult r;
  auto rng = Rng(31);
  std::normal_distribution<double> noise(0.0, 1.0);
  metrology::PowerField& w = r.power;
  for (size_t i = 0; i < n; ++i) {
    const double a = 0.1 * static_cast<double>(i), rho = 0.05 * static_cast<double>(i);
    r.centres_measurement.emplace_back(rho * std::cos(a) + 3.0, rho * std::sin(a) - 1.0,
                                       0.01 * rho * rho + 1.0 + 1e-7 * noise(rng));
    r.field.surface_design.emplace_back(rho * std::cos(a), rho * std::sin(a), 0.01 * rho * rho);
    r.source_lines.push_back(static_cast<long>(i) + 3);
    r.field.deviation_um.push_back(i % 97 == 5 ? kNaN : 0.3 * noise(rng));
    r.field.is_outlier.push_back(i % 41 == 7);
    r.field.in_aperture.push_back(rho < 20);
    for (auto* v : {&w.design_mean_sphere_dpt, &w.measured_mean_sphere_dpt, &w.design_cylinder_dpt,
                    &w.measured_cylinder_dpt, &w.mean_sphere_deviation_dpt,
                    &w.cylinder_deviation_dpt, &w.design_fitted_mean_sphere_dpt,
                    &w.design_fitted_cylinder_dpt})
      v->push_back(i % 13 == 2 ? kNaN : 2.0 + 0.01 * noise(rng));
  }
  r.source_lines.pop_back();  // the last point has no source line: CSV empty, PLY 0
  return r;
}

std::vector<std::string> SplitComma(const std::string& line) {
  std::vector<std::string> f;
  std::stringstream s(line);
  std::string x;
  while (std::getline(s, x, ',')) f.push_back(x);
  if (!line.empty() && line.back() == ',') f.emplace_back();
  return f;
}

double ReadAs(metrology::PlyType t, const char* at) {
  switch (t) {
    case metrology::PlyType::kUint8: return static_cast<unsigned char>(*at);
    case metrology::PlyType::kUint32: { uint32_t v; std::memcpy(&v, at, 4); return v; }
    case metrology::PlyType::kInt32: { int32_t v; std::memcpy(&v, at, 4); return v; }
    case metrology::PlyType::kFloat32: { float v; std::memcpy(&v, at, 4); return v; }
    case metrology::PlyType::kFloat64: { double v; std::memcpy(&v, at, 8); return v; }
    default: ADD_FAILURE() << "unexpected PLY type"; return kNaN;
  }
}

TEST(DeviationsFile, PlyHoldsTheCsvsValues) {
  const std::filesystem::path dir = ScratchDir();
  const size_t n = 1000;
  const CheckResult r = KnownResult(n);
  WriteDeviationsCsv(r, dir / "deviations.csv");
  WriteDeviationsPly(r, dir / "deviations.ply");

  const std::string ply = ReadText(dir / "deviations.ply");
  const metrology::PlyHeader h = metrology::ParsePlyHeader(ply, "deviations.ply");
  ASSERT_EQ(h.encoding, metrology::PlyEncoding::kBinaryLittle);
  const size_t v = h.Find("vertex");
  ASSERT_LT(v, h.elements.size());
  const metrology::PlyElement& e = h.elements[v];
  ASSERT_EQ(e.count, n);
  size_t record = 0;
  for (const metrology::PlyProperty& p : e.properties) record += metrology::PlySize(p.type);
  ASSERT_EQ(ply.size(), h.data_offset + n * record);  // nothing more, nothing less

  std::ifstream csv(dir / "deviations.csv");
  std::string line;
  ASSERT_TRUE(std::getline(csv, line));
  const std::vector<std::string> names = SplitComma(line);
  ASSERT_EQ(names.size(), e.properties.size());
  for (size_t c = 0; c < names.size(); ++c) {
    const std::string expect = c >= 2 && c <= 4 ? std::string(1, "xyz"[c - 2]) : names[c];
    EXPECT_EQ(e.properties[c].name, expect);
  }
  for (size_t i = 0; i < n; ++i) {
    ASSERT_TRUE(std::getline(csv, line));
    const std::vector<std::string> f = SplitComma(line);
    ASSERT_EQ(f.size(), names.size()) << line;
    const char* at = ply.data() + h.data_offset + i * record;
    for (size_t c = 0; c < f.size(); ++c) {
      const metrology::PlyType t = e.properties[c].type;
      const double got = ReadAs(t, at);
      at += metrology::PlySize(t);
      if (f[c].empty()) {  // NaN in the CSV: NaN in a float column, 0 for a missing source line
        if (t == metrology::PlyType::kInt32) EXPECT_EQ(got, 0.0);
        else EXPECT_TRUE(std::isnan(got)) << names[c] << " " << i;
        continue;
      }
      const double want = std::stod(f[c]);
      // The CSV has 10 significant digits; float32 columns hold 24 bits.
      const double tol = (t == metrology::PlyType::kFloat32 ? 1.2e-7 : 1e-9) * std::abs(want) + 1e-12;
      EXPECT_NEAR(got, want, tol) << names[c] << " of point " << i;
    }
  }
  // The project's own point reader opens it as a measurement: x y z are the measured points.
  metrology::PointSetReadOptions o;
  o.check_units = false;
  const PointSet back = metrology::ReadPointSet(dir / "deviations.ply", o);
  ASSERT_EQ(back.size(), n);
  for (size_t i = 0; i < n; ++i) EXPECT_EQ(back.points[i], r.centres_measurement[i]) << i;
}

TEST(DeviationsFile, FormatRule) {
  using F = DeviationsFormat;
  auto files = [](F f, size_t n) {
    const DeviationsFiles d = DeviationsFilesFor(f, n);
    return std::pair{d.csv, d.ply};
  };
  EXPECT_EQ(files(F::kCsv, 5'000'000), std::pair(true, false));
  EXPECT_EQ(files(F::kPly, 10), std::pair(false, true));
  EXPECT_EQ(files(F::kBoth, 10), std::pair(true, true));
  EXPECT_EQ(files(F::kAuto, kDeviationsPlyAbovePoints), std::pair(true, false));
  EXPECT_EQ(files(F::kAuto, kDeviationsPlyAbovePoints + 1), std::pair(false, true));
  for (F f : {F::kCsv, F::kPly, F::kBoth, F::kAuto}) EXPECT_EQ(ParseDeviationsFormat(ToString(f)), f);
  EXPECT_THROW(ParseDeviationsFormat("xyz"), InvalidInputError);
}

// --depth-rendering: its two words both ways, anything else refused; only egl asks for a context.
TEST(DepthRendering, ParsesItsWordsAndSaysWhoDraws) {
  for (DepthRendering r : {DepthRendering::kSoftware, DepthRendering::kEgl})
    EXPECT_EQ(ParseDepthRendering(ToString(r)), r);
  EXPECT_THROW(ParseDepthRendering("gpu"), InvalidInputError);
  CheckOptions o;
  EXPECT_EQ(o.depth_rendering, DepthRendering::kSoftware);
  EXPECT_FALSE(WantsEglRenderer(o));
  o.depth_rendering = DepthRendering::kEgl;
  EXPECT_TRUE(WantsEglRenderer(o));
  o.registration.depth_buffer_stage = false;
  EXPECT_FALSE(WantsEglRenderer(o));
}

}  // namespace
}  // namespace lensqc::qc

namespace lensqc::qc {
namespace {

// --max-memory-mb's estimate: the CSV's blocks of text cost up to 64 MiB more than the PLY (512
// bytes a row where the rows are fewer), and `auto` writes the CSV up to 200 000 points and the
// PLY beyond. The sampled estimate (for sizing the heap) agrees with the count; line ends are
// counted as the reader counts them (CRLF one, a lone CR one).
TEST(MemoryEstimate, TheCsvsTextIsAnAllowanceAndAutoFollowsTheFileItWrites) {
  const std::filesystem::path dir = testing::ScratchDir();
  auto xyz = [&](size_t n) {
    const auto path = dir / ("m" + std::to_string(n) + ".xyz");
    std::ofstream out(path);
    for (size_t i = 0; i < n; ++i) out << i << " 0 0\n";
    return path;
  };
  const auto small = xyz(1000), big = xyz(250000);
  const MemoryEstimate csv = EstimateCheckMemory(big, DeviationsFormat::kCsv);
  const MemoryEstimate ply = EstimateCheckMemory(big, DeviationsFormat::kPly);
  EXPECT_EQ(csv.points, 250000u);
  EXPECT_NEAR(csv.estimate_mb, 175 + 64 + 250000 * 340 / 1048576.0, 1e-9);
  EXPECT_NEAR(ply.estimate_mb, 175 + 250000 * 340 / 1048576.0, 1e-9);
  EXPECT_EQ(EstimateCheckMemory(big, DeviationsFormat::kAuto).estimate_mb, ply.estimate_mb);
  EXPECT_EQ(EstimateCheckMemory(big, DeviationsFormat::kBoth).estimate_mb, csv.estimate_mb);
  EXPECT_EQ(EstimateCheckMemory(small, DeviationsFormat::kAuto).estimate_mb,
            EstimateCheckMemory(small, DeviationsFormat::kCsv).estimate_mb);
  EXPECT_THROW(RequireMemoryWithin(big, 300, DeviationsFormat::kCsv), InvalidInputError);
  EXPECT_THROW(RequireMemoryWithin(big, 250, DeviationsFormat::kAuto), InvalidInputError);
  EXPECT_NEAR(EstimateCheckMemory(small, DeviationsFormat::kCsv).estimate_mb,
              175 + 1000 * (512 + 340) / 1048576.0, 1e-9);
  const MemoryEstimate sampled = SampledCheckMemoryEstimate(big, DeviationsFormat::kCsv);
  // (This file's first MiB has its shortest lines: the sample counts some 6 % more.)
  EXPECT_NEAR(static_cast<double>(sampled.points), 250000.0, 25000.0);
  EXPECT_NEAR(sampled.estimate_mb, csv.estimate_mb, 0.05 * csv.estimate_mb);
  const auto lone_cr = dir / "cr.xyz", crlf = dir / "crlf.xyz";
  {
    std::ofstream a(lone_cr, std::ios::binary), b(crlf, std::ios::binary);
    for (int i = 0; i < 3000; ++i) a << i << " 0 0\r", b << i << " 0 0\r\n";
  }
  EXPECT_EQ(EstimateCheckMemory(lone_cr, DeviationsFormat::kPly).points, 3000u);
  EXPECT_EQ(EstimateCheckMemory(crlf, DeviationsFormat::kPly).points, 3000u);
  EXPECT_NEAR(static_cast<double>(SampledCheckMemoryEstimate(lone_cr, DeviationsFormat::kPly).points),
              3000.0, 1.0);
  EXPECT_NO_THROW(RequireMemoryWithin(big, 320, DeviationsFormat::kAuto));
}

}  // namespace
}  // namespace lensqc::qc
