#include "registration/initial_guess.h"

#include <gtest/gtest.h>

#include "core/errors.h"
#include "registration/exact_refinement.h"
#include "registration_test_util.h"
#include "test_util.h"

namespace lensqc::registration {
namespace {

using testing::Misplacement;
using testing::SampleMeasurement;

// The guess must bring the pose into the exact refinement's basin: after refinement, no point's
// distance differs by more than 0.05 um from the refinement started at the truth.
void ExpectGuessReachesTheIdealFit(const ExactSurface& design,
                                   const Rigid3d& measurement_from_design,
                                   uint64_t seed) {
  const auto points = SampleMeasurement(design, measurement_from_design, 0.5, seed);
  const InitialGuessResult guess = GuessLensPose(design, points, {});
  EXPECT_TRUE(std::isfinite(guess.best_cost_um)) << guess.message;
  EXPECT_GE(guess.candidates_tried, 36);
  const ExactRefinementResult from_guess =
      RefineExact(design, points, guess.design_from_measurement, {});
  const ExactRefinementResult ideal =
      RefineExact(design, points, measurement_from_design.Inverse(), {});
  EXPECT_TRUE(from_guess.converged) << from_guess.message;
  EXPECT_LT(testing::MaxDistanceChangeUm(design, points, from_guess.design_from_measurement,
                                         ideal.design_from_measurement),
            0.05)
      << design.Describe() << ": " << guess.message;
}

TEST(GuessLensPose, FreeformFromObliqueMisplacement) {
  const auto design = testing::TestFreeform();
  ExpectGuessReachesTheIdealFit(design, Misplacement(15, 10), 21);
}

TEST(GuessLensPose, FreeformFromAnyRotationAboutZ) {
  const auto design = testing::TestFreeform();
  for (double angle : {77.0, 181.0, 265.0})
    ExpectGuessReachesTheIdealFit(
        design,
        Rigid3d::FromAxisAngle(Vec3::UnitZ(), angle * M_PI / 180, Vec3(3, -4, 12)) *
            Misplacement(15, 10, Vec3(1, 1, 0.2)),
        22);
}

TEST(GuessLensPose, ToricAndAsphereFromObliqueMisplacement) {
  ExpectGuessReachesTheIdealFit(testing::TestToric(), Misplacement(15, 10, Vec3(-0.4, 1, 0.3)), 23);
  ExpectGuessReachesTheIdealFit(testing::TestAsphere(), Misplacement(15, 10, Vec3(1, 0.2, -0.6)),
                                24);
}

TEST(GuessLensPose, ReportsRotationalSymmetry) {
  const auto asphere = testing::TestAsphere();
  const auto points = SampleMeasurement(asphere, Misplacement(15, 10), 0.5, 25);
  const InitialGuessResult sym = GuessLensPose(asphere, points, {});
  EXPECT_TRUE(sym.rotationally_symmetric) << sym.angle_cost_range_um;
  EXPECT_EQ(sym.candidates_refined, 1);
  EXPECT_EQ(sym.candidates_tried, 36);
  EXPECT_NE(sym.message.find("rotationally symmetric"), std::string::npos);

  const auto freeform = testing::TestFreeform();
  const InitialGuessResult asym =
      GuessLensPose(freeform, SampleMeasurement(freeform, Misplacement(15, 10), 0.5, 26), {});
  EXPECT_FALSE(asym.rotationally_symmetric);
  EXPECT_GT(asym.angle_cost_range_um, 10.0);
}

TEST(GuessLensPose, FindsTheOpticalAxisAndApex) {
  const auto design = testing::TestToric();
  const Rigid3d measurement_from_design = Misplacement(15, 10);
  const auto points = SampleMeasurement(design, measurement_from_design, 0.5, 27);
  const InitialGuessResult guess = GuessLensPose(design, points, {});
  const Vec3 true_axis = measurement_from_design.rotation * Vec3::UnitZ();
  EXPECT_GT(guess.measured_axis.dot(true_axis), std::cos(0.5 * M_PI / 180));
  EXPECT_LT((guess.measured_apex_mm - measurement_from_design * guess.design_apex_mm).norm(), 0.5);
}

TEST(GuessLensPose, InvalidInputThrows) {
  const auto design = testing::TestSphere();
  EXPECT_THROW(GuessLensPose(design, {Vec3::Zero()}, {}), InvalidInputError);
  InitialGuessOptions o;
  o.coarse_angle_steps = 0;
  EXPECT_THROW(o.Validate(), InvalidInputError);
  o = {};
  o.scan_points = 9;
  EXPECT_THROW(o.Validate(), InvalidInputError);
  o = {};
  o.race_iterations = 0;
  EXPECT_THROW(o.Validate(), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::registration
