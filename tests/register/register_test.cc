// Range-grid PLY reading and depth-buffer scan registration: on synthetic height fields with
// known transforms, and on the Stanford bunny and dragon scans (../shared/data, skipped when
// absent) started 5 deg and 5 mm from Stanford's alignment.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "core/errors.h"
#include "metrology/range_grid_ply.h"
#include "height_field.h"
#include "register_pairs.h"
#include "registration/scan_registration.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"
#include "test_util.h"

namespace lensqc {
namespace {

using registration::ScanRegistrationOptions;

double Height(double x, double y) { return testing::BumpedFreeformHeight(x, y); }

Mesh HeightFieldMesh(double x0, double x1, double y0, double y1, double h) {
  return testing::HeightFieldMesh(Height, x0, x1, y0, y1, h);
}

Vec3 MeanNormal(const Mesh& m) {
  Vec3 n = Vec3::Zero();
  for (const auto& t : m.triangles)
    n += (m.vertices[t[1]] - m.vertices[t[0]]).cross(m.vertices[t[2]] - m.vertices[t[0]]);
  return n.normalized();
}

// A 4 x 3 range grid: row 0 and 1 on the plane z = 0 with 1 mm steps, row 2 behind a depth step
// of 50 mm (a silhouette), one cell of row 1 empty.
std::string SmallRangeGrid(const std::string& format = "ascii") {
  std::string s = "ply\nformat " + format +
                  " 1.0\nobj_info num_cols 4\nobj_info num_rows 3\nelement vertex 11\n"
                  "property float x\nproperty float y\nproperty float z\n"
                  "element range_grid 12\nproperty list uchar int vertex_indices\nend_header\n";
  for (int c = 0; c < 4; ++c) s += std::to_string(c) + " 0 0\n";
  for (int c = 0; c < 3; ++c) s += std::to_string(c) + " 1 0\n";
  for (int c = 0; c < 4; ++c) s += std::to_string(c) + " 2 -50\n";
  s += "1 0\n1 1\n1 2\n1 3\n";   // row 0
  s += "1 4\n1 5\n1 6\n0\n";     // row 1, last cell empty
  s += "1 7\n1 8\n1 9\n1 10\n";  // row 2
  return s;
}

std::filesystem::path WriteText(const std::filesystem::path& path, const std::string& text) {
  std::ofstream(path) << text;
  return path;
}

TEST(RangeGridPly, TriangulatesTheGridAndSkipsDepthSteps) {
  const auto dir = testing::ScratchDir();
  const auto path = WriteText(dir / "grid.ply", SmallRangeGrid());
  EXPECT_TRUE(metrology::IsRangeGridPly(path));
  metrology::RangeGridReport report;
  const Mesh m = metrology::ReadRangeGridPly(path, {}, &report);
  EXPECT_EQ(report.num_cols, 4);
  EXPECT_EQ(report.num_rows, 3);
  EXPECT_EQ(report.valid_cells, 11u);
  EXPECT_EQ(m.NumVertices(), 11u);
  EXPECT_DOUBLE_EQ(report.median_step, 1.0);
  // Row 0-1: two full quads (4 triangles) and one quad with 3 corners (1 triangle); every
  // triangle reaching row 2 spans the 50 mm step and is left out.
  EXPECT_EQ(m.NumTriangles(), 5u);
  EXPECT_EQ(report.skipped_discontinuity, 5u);
  for (const auto& t : m.triangles)
    for (uint32_t v : t) EXPECT_LT(v, 7u);
  EXPECT_GT(MeanNormal(m).z(), 0.99);  // wound towards the scanner (+z)
  metrology::RangeGridOptions away;
  away.towards_scanner = -Vec3::UnitZ();
  EXPECT_LT(MeanNormal(metrology::ReadRangeGridPly(path, away)).z(), -0.99);
}

TEST(RangeGridPly, RejectsInvalidFiles) {
  const auto dir = testing::ScratchDir();
  EXPECT_THROW(metrology::ReadRangeGridPly(dir / "missing.ply"), IoError);
  EXPECT_THROW(
      metrology::ReadRangeGridPly(WriteText(dir / "b.ply", SmallRangeGrid("binary_little_endian"))),
      InvalidInputError);
  std::string bad_index = SmallRangeGrid();
  bad_index.replace(bad_index.find("1 10\n"), 5, "1 99\n");
  EXPECT_THROW(metrology::ReadRangeGridPly(WriteText(dir / "i.ply", bad_index)), InvalidInputError);
  std::string bad_size = SmallRangeGrid();
  bad_size.replace(bad_size.find("num_rows 3"), 10, "num_rows 4");
  EXPECT_THROW(metrology::ReadRangeGridPly(WriteText(dir / "s.ply", bad_size)), InvalidInputError);
  const auto plain =
      WriteText(dir / "plain.ply",
                "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                "property float y\nproperty float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n");
  EXPECT_FALSE(metrology::IsRangeGridPly(plain));
  EXPECT_THROW(metrology::ReadRangeGridPly(plain), InvalidInputError);
  metrology::RangeGridOptions o;
  o.max_edge_factor = 1.0;
  EXPECT_THROW(o.Validate(), InvalidInputError);
}

class ScanRegistrationTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    context_ = new render::EglContext();
    renderer_ = new render::DepthRenderer(*context_);
  }
  static void TearDownTestSuite() {
    delete renderer_;
    delete context_;
  }
  static render::EglContext* context_;
  static render::DepthRenderer* renderer_;
};
render::EglContext* ScanRegistrationTest::context_ = nullptr;
render::DepthRenderer* ScanRegistrationTest::renderer_ = nullptr;

// Two "scans" of the height field overlapping over x in [-15, 15]: fixed covers [-40, 15],
// moving [-15, 40], given in its own frame (moving = truth^-1 * world).
struct SyntheticPair {
  Mesh fixed;
  Mesh moving;
  Rigid3d truth;  // fixed_from_moving
  Vec3 moving_centroid = Vec3::Zero();
};

SyntheticPair MakeSyntheticPair() {
  SyntheticPair p;
  p.fixed = HeightFieldMesh(-40, 15, -25, 25, 1.0);
  p.moving = HeightFieldMesh(-15, 40, -25, 25, 1.0);
  p.truth = Rigid3d::FromAxisAngle(Vec3(0.2, 1, 0.3), 0.4, Vec3(12, -3, 5));
  p.moving.Transform(p.truth.Inverse());
  for (const Vec3& v : p.moving.vertices) p.moving_centroid += v;
  p.moving_centroid /= double(p.moving.NumVertices());
  return p;
}

ScanRegistrationOptions TwoLevels() {
  ScanRegistrationOptions o;
  o.pixels = 192;
  o.levels = {{8, 1000}, {3, 40000}};
  return o;
}

TEST_F(ScanRegistrationTest, RecoversAKnownTransformOverAPartialOverlap) {
  const SyntheticPair p = MakeSyntheticPair();
  const Rigid3d start = testing::Perturb(p.truth, p.moving_centroid, 3.0, 3.0);
  const registration::ScanRegistrationResult r =
      registration::RegisterScans(*renderer_, p.fixed, p.moving, start, TwoLevels());
  const testing::PoseError e = testing::ErrorOf(r.fixed_from_moving, p.truth, p.moving_centroid);
  EXPECT_TRUE(r.converged) << r.termination;
  EXPECT_LT(e.rotation_deg, 0.05);
  EXPECT_LT(e.displacement, 0.05);  // mm, with 1 mm sampling
  EXPECT_DOUBLE_EQ(r.spacing, registration::MedianEdgeLength(p.fixed));
  // The moving columns x = -15..19 lie within the overlap distance (4 spacings) of the fixed scan.
  EXPECT_NEAR(r.overlap_fraction, 35.0 / 56.0, 0.03);
  EXPECT_LT(r.residual_rms, 0.05);
  ASSERT_EQ(r.levels.size(), 2u);
  EXPECT_GE(r.views.size(), 1u);
  EXPECT_GT(r.levels[1].samples, 0);
  EXPECT_LE(r.levels[0].samples, 1000);
  EXPECT_LE(r.levels[1].samples, 40000);
  EXPECT_EQ(r.evaluations, r.levels[0].evaluations + r.levels[1].evaluations);
  // The finest level is refined by Gauss-Newton, the coarse one searched by BOBYQA.
  EXPECT_NE(r.levels[0].termination.find("bobyqa"), std::string::npos);
  EXPECT_NE(r.levels[1].termination.find("gauss-newton: converged"), std::string::npos);
}

TEST_F(ScanRegistrationTest, AcceptsExplicitViews) {
  const SyntheticPair p = MakeSyntheticPair();
  ScanRegistrationOptions o = TwoLevels();
  o.views = {{Vec3(0, 0, -1), Vec3(0, 0, 0), 20.0}, {Vec3(0.5, 0, -1), Vec3(0, 0, 0), 0.0}};
  const Rigid3d start = testing::Perturb(p.truth, p.moving_centroid, 2.0, 2.0);
  const registration::ScanRegistrationResult r =
      registration::RegisterScans(*renderer_, p.fixed, p.moving, start, o);
  const testing::PoseError e = testing::ErrorOf(r.fixed_from_moving, p.truth, p.moving_centroid);
  EXPECT_LT(e.rotation_deg, 0.1);
  EXPECT_LT(e.displacement, 0.1);
  ASSERT_EQ(r.views.size(), 2u);
  EXPECT_NEAR(r.views[0].half_width, 20.0, 1e-9);
}

TEST_F(ScanRegistrationTest, RejectsInvalidInput) {
  const SyntheticPair p = MakeSyntheticPair();
  ScanRegistrationOptions o = TwoLevels();
  o.levels = {};
  EXPECT_THROW(o.Validate(), InvalidInputError);
  o.levels = {{0, 1000}};
  EXPECT_THROW(o.Validate(), InvalidInputError);  // no trim depth
  o.levels = {{4, 10}};
  EXPECT_THROW(o.Validate(), InvalidInputError);  // too few samples
  o = TwoLevels();
  o.max_tilt_deg = 90;
  EXPECT_THROW(o.Validate(), InvalidInputError);
  EXPECT_THROW(registration::RegisterScans(*renderer_, p.fixed, Mesh{}, p.truth, TwoLevels()),
               InvalidInputError);  // no triangles
  const Rigid3d far_away(Eigen::Quaterniond::Identity(), Vec3(1000, 0, 0));
  EXPECT_THROW(registration::RegisterScans(*renderer_, p.fixed, p.moving, far_away, TwoLevels()),
               InvalidInputError);  // no overlap: nothing to register
}

TEST_F(ScanRegistrationTest, AnInfiniteTrimKeepsEverySample) {
  const SyntheticPair p = MakeSyntheticPair();
  const Rigid3d start = testing::Perturb(p.truth, p.moving_centroid, 1.0, 1.0);
  ScanRegistrationOptions o = TwoLevels();
  o.levels = {{INFINITY, 1000}, {INFINITY, 40000}};
  const registration::ScanRegistrationResult r =
      registration::RegisterScans(*renderer_, p.fixed, p.moving, start, o);
  EXPECT_TRUE(std::isfinite(r.levels[0].cost));
  EXPECT_EQ(r.trimmed_fraction, 0.0);
  EXPECT_TRUE(r.converged) << r.termination;
}

// A fixed mesh of degenerate triangles has no sampling step to scale the options by.
TEST_F(ScanRegistrationTest, ADegenerateFixedMeshIsRejected) {
  const SyntheticPair p = MakeSyntheticPair();
  Mesh degenerate;
  degenerate.vertices = {Vec3(1, 2, 3), Vec3(1, 2, 3), Vec3(1, 2, 3)};
  degenerate.triangles = {{0, 1, 2}};
  EXPECT_THROW(
      registration::RegisterScans(*renderer_, degenerate, p.moving, p.truth, TwoLevels()),
      InvalidInputError);
}

TEST_F(ScanRegistrationTest, OverlapFractionAndMedianEdge) {
  Mesh a = HeightFieldMesh(0, 10, 0, 10, 1.0);
  for (Vec3& v : a.vertices) v.z() = 0;  // a flat unit grid: edges 1, 1 and sqrt(2)
  EXPECT_NEAR(registration::MedianEdgeLength(a), 1.0, 1e-12);
  EXPECT_DOUBLE_EQ(registration::OverlapFraction(a, a, Rigid3d(), 0.1), 1.0);
  // Shifted by 5.5 along x: the moving columns x = 0..5 land on x = 5.5..10.5, each 0.5 from a
  // fixed column; 6 of its 11 columns.
  const Rigid3d shift(Eigen::Quaterniond::Identity(), Vec3(5.5, 0, 0));
  EXPECT_NEAR(registration::OverlapFraction(a, a, shift, 0.6), 6.0 / 11.0, 1e-12);
  EXPECT_EQ(registration::MedianEdgeLength(Mesh{}), 0.0);
  EXPECT_EQ(registration::OverlapFraction(a, Mesh{}, Rigid3d(), 1.0), 0.0);
}

TEST_F(ScanRegistrationTest, AutomaticInitialGuessOnASyntheticPair) {
  const SyntheticPair p = MakeSyntheticPair();
  const registration::ScanInitialGuessResult g =
      registration::GuessScanPose(*renderer_, p.fixed, p.moving, TwoLevels());
  const registration::ScanRegistrationResult r =
      registration::RegisterScans(*renderer_, p.fixed, p.moving, g.fixed_from_moving, TwoLevels());
  const testing::PoseError e = testing::ErrorOf(r.fixed_from_moving, p.truth, p.moving_centroid);
  EXPECT_GT(g.candidates_scored, 10);
  EXPECT_GE(g.candidates_refined, 1);
  EXPECT_LT(e.rotation_deg, 0.1);
  EXPECT_LT(e.displacement, 0.1);
}

// ---- The Stanford scans ----

std::filesystem::path DataOrSkip() { return testing::SharedDataDir(); }

#define SKIP_WITHOUT_DATA(dir)                                                                \
  if ((dir).empty() || !std::filesystem::exists((dir) / "stanford_bunny_scans" / "bun.conf")) \
  GTEST_SKIP() << "Stanford scans not found: set LENSQC_SHARED_DATA to the folder holding "   \
                  "stanford_bunny_scans/ and stanford_dragon_stand_scans/ (../shared/data)"

// bun.conf maps a scan into the common frame by p = R(q)^T p + t: with the transpose 92 % of
// bun045 lies within 1 mm of bun000, with R(q) itself almost nothing does.
TEST(StanfordConf, TransposedQuaternionAlignsTheScans) {
  const auto data = DataOrSkip();
  SKIP_WITHOUT_DATA(data);
  const auto dir = data / "stanford_bunny_scans";
  const auto conf = testing::ReadStanfordConf(dir / "bun.conf");
  ASSERT_EQ(conf.size(), 10u);
  const Mesh fixed = metrology::ReadRangeGridPly(dir / "bun000.ply");
  const Mesh moving = metrology::ReadRangeGridPly(dir / "bun045.ply");
  const Rigid3d transposed = conf.at("bun000.ply").Inverse() * conf.at("bun045.ply");
  const Rigid3d c045 = conf.at("bun045.ply");
  const Rigid3d plain =
      conf.at("bun000.ply").Inverse() * Rigid3d(c045.rotation.conjugate(), c045.translation);
  const double with_transpose = registration::OverlapFraction(fixed, moving, transposed, 1e-3);
  const double without = registration::OverlapFraction(fixed, moving, plain, 1e-3);
  EXPECT_GT(with_transpose, 0.9);
  EXPECT_LT(without, 0.2);
}

class StanfordPairTest : public ScanRegistrationTest,
                         public ::testing::WithParamInterface<testing::ScanPair> {};

TEST_P(StanfordPairTest, RecoversStanfordsAlignmentFrom5DegAnd5mm) {
  const auto data = DataOrSkip();
  SKIP_WITHOUT_DATA(data);
  const testing::LoadedPair lp = testing::LoadPair(data, GetParam());
  const Rigid3d start = testing::Perturb(lp.truth, lp.moving_centroid, 5.0, 5e-3);
  const ScanRegistrationOptions o;  // the defaults, as the bench runs
  const registration::ScanRegistrationResult r =
      registration::RegisterScans(*renderer_, lp.fixed, lp.moving, start, o);
  const testing::PoseError e = testing::ErrorOf(r.fixed_from_moving, lp.truth, lp.moving_centroid);
  RecordProperty("rotation_deg", std::to_string(e.rotation_deg));
  RecordProperty("displacement_mm", std::to_string(e.displacement * 1e3));
  EXPECT_LT(e.rotation_deg, 0.2) << GetParam().label;
  EXPECT_LT(e.displacement, 0.5e-3) << GetParam().label;
  EXPECT_GT(r.overlap_fraction, 0.5);
}

INSTANTIATE_TEST_SUITE_P(Stanford,
                         StanfordPairTest,
                         ::testing::ValuesIn(testing::StanfordPairs()),
                         [](const ::testing::TestParamInfo<testing::ScanPair>& info) {
                           std::string name;
                           for (char c : info.param.label)
                             if (std::isalnum(static_cast<unsigned char>(c))) name += c;
                           return name;
                         });

TEST_F(ScanRegistrationTest, StanfordAutomaticInitialGuessBun045ToBun000) {
  const auto data = DataOrSkip();
  SKIP_WITHOUT_DATA(data);
  const testing::LoadedPair lp = testing::LoadPair(data, testing::StanfordPairs()[0]);
  const ScanRegistrationOptions o;  // the defaults, as the bench runs
  registration::ScanInitialGuessOptions go;
  go.refine_candidates = 2;  // keeps the test fast; the bench refines the default 4
  const registration::ScanInitialGuessResult g =
      registration::GuessScanPose(*renderer_, lp.fixed, lp.moving, o, go);
  const registration::ScanRegistrationResult r =
      registration::RegisterScans(*renderer_, lp.fixed, lp.moving, g.fixed_from_moving, o);
  const testing::PoseError e = testing::ErrorOf(r.fixed_from_moving, lp.truth, lp.moving_centroid);
  EXPECT_LT(e.rotation_deg, 0.2);
  EXPECT_LT(e.displacement, 0.5e-3);
}

}  // namespace
}  // namespace lensqc
