// The depth-buffer stage on the machine's EGL (llvmpipe without a GPU) and on the CPU rasteriser.
// The EGL tests are skipped, with the reason, where no EGL context can be created at all.
#include "registration/depth_registration.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <limits>
#include <memory>

#include "core/errors.h"
#include "registration/exact_refinement.h"
#include "registration/lens_registration.h"
#include "registration_test_util.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"
#include "render/view.h"
#include "test_util.h"

namespace lensqc::registration {
namespace {

using testing::Misplacement;
using testing::SampleMeasurement;

class DepthRegistration : public ::testing::Test {
 protected:
  void SetUp() override {
    try {
      context_ = std::make_unique<render::EglContext>();
    } catch (const RenderError& e) {
      GTEST_SKIP() << "no EGL context: " << e.what();
    }
    renderer_ = std::make_unique<render::DepthRenderer>(*context_);
  }
  void TearDown() override {
    renderer_.reset();
    context_.reset();
  }
  std::unique_ptr<render::EglContext> context_;
  std::unique_ptr<render::DepthRenderer> renderer_;
};

// The set-up the depth-stage variants were compared on: a freeform started 0.5 mm / 1 deg off; the depth stage alone must come within
// the sag of its pixels and triangles of the ideal fit.
// The freeform measured 15 deg / 10 mm misplaced with 0.3 um noise, and a start 0.5 mm / 1 deg
// from the truth.
struct FreeformCase {
  decltype(testing::TestFreeform()) design = testing::TestFreeform();
  Rigid3d measurement_from_design = Misplacement(15, 10);
  std::vector<Vec3> points = SampleMeasurement(design, measurement_from_design, 0.3, 51);
  Rigid3d truth = measurement_from_design.Inverse();
  Rigid3d start =
      Rigid3d::FromAxisAngle(Vec3(0.3, 1, 0.2), M_PI / 180, Vec3(0.3, -0.3, 0.25)) * truth;
};

TEST_F(DepthRegistration, FreeformFromHalfAMillimetreAndOneDegree) {
  const FreeformCase c;
  const auto& [design, measurement_from_design, points, truth, start] = c;
  const DepthRegistrationResult r = RegisterByDepthBuffer(renderer_.get(), design, points, start, {});
  ASSERT_EQ(r.levels.size(), 3u);
  EXPECT_TRUE(r.converged) << r.termination;
  for (const DepthLevelReport& level : r.levels) {
    EXPECT_GT(level.evaluations, 10);
    EXPECT_GT(level.overlap_fraction, 0.99);
    EXPECT_LE(level.achieved_chord_mm, level.chord_mm);
  }
  const ExactRefinementResult ideal = RefineExact(design, points, truth, {});
  const double error_um = testing::MaxDistanceChangeUm(design, points, r.design_from_measurement,
                                                       ideal.design_from_measurement);
  EXPECT_LT(error_um, 0.5) << "depth stage alone";
  EXPECT_LT(r.levels.back().rms_um, 0.5);
}

// A cloud larger than max_points is thinned to every k-th point for the stage: the same
// accuracy from a few thousand points as from all of them.
TEST_F(DepthRegistration, AThinnedCloudRegistersAsWell) {
  const FreeformCase c;
  const auto& [design, measurement_from_design, points, truth, start] = c;
  DepthRegistrationOptions o;
  o.max_points = static_cast<int>(points.size() / 4);
  const DepthRegistrationResult thinned = RegisterByDepthBuffer(renderer_.get(), design, points, start, o);
  EXPECT_LE(thinned.points_used, points.size() / 4);
  EXPECT_GE(thinned.points_used, points.size() / 5);
  o.max_points = 0;
  const DepthRegistrationResult all = RegisterByDepthBuffer(renderer_.get(), design, points, start, o);
  EXPECT_EQ(all.points_used, points.size());
  const ExactRefinementResult ideal = RefineExact(design, points, truth, {});
  EXPECT_LT(testing::MaxDistanceChangeUm(design, points, thinned.design_from_measurement,
                                         ideal.design_from_measurement),
            0.5);
  EXPECT_LT(testing::MaxDistanceChangeUm(design, points, all.design_from_measurement,
                                         ideal.design_from_measurement),
            0.5);
}

TEST_F(DepthRegistration, RegisterLensRunsAndReportsTheDepthStage) {
  const auto design = testing::TestToric();
  const Rigid3d measurement_from_design = Misplacement(15, 10, Vec3(1, -1, 0.5));
  const auto points = SampleMeasurement(design, measurement_from_design, 0.5, 52);
  const LensRegistrationOptions options;
  const RegistrationResult r = RegisterLens(design, points, options, renderer_.get());
  ASSERT_EQ(r.stages.size(), 3u);
  EXPECT_EQ(r.stages[1].name, "depth buffer");
  EXPECT_EQ(r.stages[1].evaluations_per_level.size(), 3u);
  EXPECT_LT(r.stages[1].residual_rms_um, 1.0) << r.BriefReport();
  EXPECT_TRUE(r.converged) << r.BriefReport();
  const ExactRefinementResult ideal =
      RefineExact(design, points, measurement_from_design.Inverse(), options.exact);
  EXPECT_LT(testing::MaxDistanceChangeUm(design, points, r.design_from_measurement,
                                         ideal.design_from_measurement),
            0.2)
      << r.BriefReport();
}

// The CPU rasteriser (no renderer given) draws the same images as the EGL renderer to float
// rounding: the same evaluations, the same pose to far below the stage's own accuracy, and the
// same accuracy against the ideal fit. Runs without EGL too (the second half is then skipped).
TEST(DepthRegistrationOnTheCpu, FreeformAsAccurateAsOnTheGpu) {
  const FreeformCase c;
  const auto& [design, measurement_from_design, points, truth, start] = c;
  const DepthRegistrationResult cpu = RegisterByDepthBuffer(nullptr, design, points, start, {});
  EXPECT_TRUE(cpu.converged) << cpu.termination;
  const ExactRefinementResult ideal = RefineExact(design, points, truth, {});
  EXPECT_LT(testing::MaxDistanceChangeUm(design, points, cpu.design_from_measurement,
                                         ideal.design_from_measurement),
            0.5);
  EXPECT_LT(cpu.levels.back().rms_um, 0.5);
  std::unique_ptr<render::EglContext> context;
  try {
    context = std::make_unique<render::EglContext>();
  } catch (const RenderError& e) {
    GTEST_SKIP() << "no EGL context to compare with: " << e.what();
  }
  render::DepthRenderer renderer(*context);
  const DepthRegistrationResult gpu = RegisterByDepthBuffer(&renderer, design, points, start, {});
  // Float-rounding differences of the images send the derivative-free optimiser along other
  // paths, which end within its stopping tolerance (1 urad, 0.5 um) of each other.
  const double apart_um = testing::MaxDistanceChangeUm(design, points, cpu.design_from_measurement,
                                                       gpu.design_from_measurement);
  EXPECT_LT(apart_um, 0.5);
  for (size_t k = 0; k < cpu.levels.size(); ++k)
    EXPECT_NEAR(cpu.levels[k].rms_um, gpu.levels[k].rms_um, 0.1) << "level " << k;
  std::printf("CPU and EGL poses %.3f um apart; finest level RMS %.4f / %.4f um\n", apart_um,
              cpu.levels.back().rms_um, gpu.levels.back().rms_um);
}

// A start known to lie within a few micrometres (RegisterLens after its refined guess): the levels
// whose chord is coarser than its residual RMS are skipped, said so, and the finest level alone
// reaches the same accuracy; with skip_coarse_levels off, or no RMS known, every level runs.
TEST(DepthRegistrationOnTheCpu, LevelsCoarserThanAKnownStartAreSkipped) {
  const FreeformCase c;
  const auto& [design, measurement_from_design, points, truth, start] = c;
  const Rigid3d near_start =
      Rigid3d::FromAxisAngle(Vec3(0.3, 1, 0.2), 2e-5, Vec3(0.001, -0.001, 0.0005)) * truth;
  const ExactRefinementResult ideal = RefineExact(design, points, truth, {});
  const DepthRegistrationResult skipped =
      RegisterByDepthBuffer(nullptr, design, points, near_start, {}, 1.5);
  ASSERT_EQ(skipped.levels.size(), 3u);
  for (int k : {0, 1}) {
    EXPECT_TRUE(skipped.levels[k].skipped) << k;
    EXPECT_EQ(skipped.levels[k].evaluations, 0) << k;
    EXPECT_EQ(skipped.levels[k].triangles, 0u) << k;  // not tessellated at all
    EXPECT_EQ(skipped.levels[k].chord_mm, DepthRegistrationOptions{}.chords_mm[k]) << k;
    EXPECT_NE(skipped.levels[k].termination.find("coarser than the starting pose"),
              std::string::npos)
        << skipped.levels[k].termination;
  }
  EXPECT_FALSE(skipped.levels[2].skipped);
  EXPECT_GT(skipped.levels[2].evaluations, 10);
  EXPECT_TRUE(skipped.converged) << skipped.termination;
  EXPECT_LT(testing::MaxDistanceChangeUm(design, points, skipped.design_from_measurement,
                                         ideal.design_from_measurement),
            0.5);
  // Even a start said to be exact keeps the finest level.
  const DepthRegistrationResult exact_start =
      RegisterByDepthBuffer(nullptr, design, points, near_start, {}, 0.0);
  EXPECT_FALSE(exact_start.levels.back().skipped);
  DepthRegistrationOptions every;
  every.skip_coarse_levels = false;
  for (const DepthRegistrationResult& r :
       {RegisterByDepthBuffer(nullptr, design, points, near_start, every, 1.5),
        RegisterByDepthBuffer(nullptr, design, points, near_start, {})})
    for (const DepthLevelReport& level : r.levels) {
      EXPECT_FALSE(level.skipped);
      EXPECT_GT(level.evaluations, 0);
    }
}

// A level's view depends on the design alone, so its image can be drawn before the registration
// (a check draws it beside the guess, a batch once for all its lenses of a design): the stage with
// images drawn beforehand is the stage that draws them, pose for pose; an image of another size
// is refused.
TEST(DepthRegistrationOnTheCpu, ImagesDrawnBeforehandGiveTheSameRegistration) {
  const FreeformCase c;
  const auto& [design, measurement_from_design, points, truth, start] = c;
  const DepthRegistrationOptions o;
  std::vector<Mesh> meshes;
  std::vector<std::shared_ptr<const DrawnDepthLevel>> drawn;
  for (size_t k = 0; k < o.chords_mm.size(); ++k) {
    meshes.push_back(design.Tessellate(o.chords_mm[k]).mesh);
    drawn.push_back(
        std::make_shared<const DrawnDepthLevel>(DrawDepthLevel(meshes[k], o.pixels[k], o)));
  }
  const DepthRegistrationResult own = RegisterByDepthBuffer(nullptr, meshes, points, start, o);
  const DepthRegistrationResult given =
      RegisterByDepthBuffer(nullptr, meshes, points, start, o,
                            std::numeric_limits<double>::infinity(), drawn);
  EXPECT_TRUE(given.converged) << given.termination;
  EXPECT_EQ(given.evaluations, own.evaluations);
  EXPECT_TRUE(given.design_from_measurement.rotation.isApprox(own.design_from_measurement.rotation,
                                                              0.0));
  EXPECT_EQ(given.design_from_measurement.translation, own.design_from_measurement.translation);
  const render::View view = DepthLevelView(meshes.back(), o.pixels.back(), o);
  EXPECT_EQ(view.width_px, o.pixels.back());
  // Another size, another margin, another level's mesh: each refused before any level runs.
  const std::shared_ptr<const DrawnDepthLevel> right = drawn.back();
  DepthRegistrationOptions wider = o;
  wider.view_margin_mm = 3.0;
  for (const DrawnDepthLevel& wrong :
       {DrawDepthLevel(meshes.back(), o.pixels.back() / 2, o),
        DrawDepthLevel(meshes.back(), o.pixels.back(), wider),
        DrawDepthLevel(meshes[0], o.pixels.back(), o)}) {
    drawn.back() = std::make_shared<const DrawnDepthLevel>(wrong);
    EXPECT_THROW(RegisterByDepthBuffer(nullptr, meshes, points, start, o,
                                       std::numeric_limits<double>::infinity(), drawn),
                 InvalidInputError);
  }
  drawn.back() = right;
  drawn.pop_back();
  EXPECT_THROW(RegisterByDepthBuffer(nullptr, meshes, points, start, o,
                                     std::numeric_limits<double>::infinity(), drawn),
               InvalidInputError);
}

TEST_F(DepthRegistration, MeshLevelsMustMatchTheViewports) {
  const auto design = testing::TestSphere();
  const auto points = SampleMeasurement(design, Rigid3d(), 0.0, 53);
  const std::vector<Mesh> one_level = {design.Tessellate(0.002).mesh};
  EXPECT_THROW(RegisterByDepthBuffer(renderer_.get(), one_level, points, Rigid3d(), {}), InvalidInputError);
  DepthRegistrationOptions o;
  o.pixels = {256};
  const DepthRegistrationResult r = RegisterByDepthBuffer(renderer_.get(), one_level, points, Rigid3d(), o);
  ASSERT_EQ(r.levels.size(), 1u);
  EXPECT_EQ(r.levels[0].chord_mm, 0.0);  // not known for given meshes
  EXPECT_LT(r.levels[0].rms_um, 1.0);
}

TEST(DepthRegistrationOptions, ValidateNamesTheField) {
  {
    DepthRegistrationOptions m;
    m.max_points = -1;
    EXPECT_THROW(m.Validate(), InvalidInputError);
  }
  DepthRegistrationOptions o;
  o.trim_fraction = 0.6;
  try {
    o.Validate();
    FAIL();
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("trim_fraction"), std::string::npos);
  }
  o.trim_fraction = 0;
  o.pixels = {};
  EXPECT_THROW(o.Validate(), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::registration
