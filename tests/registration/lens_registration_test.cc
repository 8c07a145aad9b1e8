#include "registration/lens_registration.h"

#include <gtest/gtest.h>

#include "core/errors.h"
#include "registration/thinning.h"
#include "registration_test_util.h"
#include "test_util.h"

namespace lensqc::registration {
namespace {

using testing::Misplacement;
using testing::SampleMeasurement;

struct Case {
  const char* name;
  const ExactSurface* design;
  size_t undetermined;
};

// From the automatic initial guess, 10 mm + 15 deg off, 0.5 um noise: no measured point's distance
// to the design changes by more than 0.2 um against the ideal least-squares fit (the exact
// refinement started at the true transform).
TEST(RegisterLens, MatchesTheIdealFitOnEveryFixture) {
  const auto sphere = testing::TestSphere();
  const auto toric = testing::TestToric();
  const auto asphere = testing::TestAsphere();
  const auto freeform = testing::TestFreeform();
  const Case cases[] = {{"sphere", &sphere, 3},
                        {"toric", &toric, 1},
                        {"asphere", &asphere, 1},
                        {"freeform", &freeform, 0}};
  uint64_t seed = 31;
  for (const Case& c : cases) {
    const Rigid3d measurement_from_design =
        Misplacement(15, 10, Vec3(0.5, 0.5, 0.3 * double(seed % 3)));
    const auto points = SampleMeasurement(*c.design, measurement_from_design, 0.5, seed++);
    const LensRegistrationOptions options;
    const RegistrationResult r = RegisterLens(*c.design, points, options);
    const ExactRefinementResult ideal =
        RefineExact(*c.design, points, measurement_from_design.Inverse(), options.exact);
    EXPECT_TRUE(r.converged) << c.name << ": " << r.BriefReport();
    EXPECT_EQ(r.undetermined.size(), c.undetermined) << c.name << ": " << r.BriefReport();
    EXPECT_LT(testing::MaxDistanceChangeUm(*c.design, points, r.design_from_measurement,
                                           ideal.design_from_measurement),
              0.2)
        << c.name << ": " << r.BriefReport();
    EXPECT_NEAR(r.residual_rms_um, 0.5, 0.06) << c.name;
    EXPECT_GT(r.overlap_fraction, 0.99) << c.name;
    // Without an EGL renderer the depth-buffer stage draws its images on the CPU.
    ASSERT_EQ(r.stages.size(), 3u);
    EXPECT_EQ(r.stages[0].name, "initial guess");
    EXPECT_EQ(r.stages[1].name, "depth buffer");
    EXPECT_EQ(r.stages[2].name, "exact refinement");
    EXPECT_EQ(r.rotationally_symmetric, c.undetermined > 0 && c.design != &toric) << c.name;
    // Where the pose is fully determined, it is the true one to within the noise's effect.
    if (c.undetermined == 0) {
      EXPECT_LT(
          testing::MaxErrorInSigmas(r.design_from_measurement, measurement_from_design.Inverse(),
                                    r.standard_uncertainty),
          5.0)
          << r.BriefReport();
    }
  }
}

// No guess and no depth-buffer stage: the exact refinement from a start 3 mrad and 0.05 mm from
// the truth.
LensRegistrationOptions StartNear(const Rigid3d& measurement_from_design) {
  LensRegistrationOptions o;
  o.automatic_initial_guess = false;
  o.depth_buffer_stage = false;  // the exact refinement alone
  o.initial_design_from_measurement =
      Rigid3d::FromAxisAngle(Vec3(1, 0, 0), 0.003, Vec3(0.05, 0, 0)) *
      measurement_from_design.Inverse();
  return o;
}

TEST(RegisterLens, StartsFromAGivenPoseWithoutTheGuess) {
  const auto freeform = testing::TestFreeform();
  const Rigid3d measurement_from_design = Misplacement(2, 1);
  const auto points = SampleMeasurement(freeform, measurement_from_design, 0.3, 41);
  const LensRegistrationOptions o = StartNear(measurement_from_design);
  const RegistrationResult r = RegisterLens(freeform, points, o);
  ASSERT_EQ(r.stages.size(), 1u);
  EXPECT_TRUE(r.converged);
  EXPECT_LT(testing::MaxErrorInSigmas(r.design_from_measurement, measurement_from_design.Inverse(),
                                      r.standard_uncertainty),
            5.0)
      << r.BriefReport();
  EXPECT_NE(r.BriefReport().find("exact refinement"), std::string::npos);
}

// Each stage's exact RMS is the RMS of the points' signed distances at its pose (those with a
// converged foot point inside the face): the depth-buffer stage's as the exact stage's first pass
// measures it, the same figure as projecting every point at that pose anew.
TEST(RegisterLens, TheDepthStagesExactRmsIsItsPosesOwn) {
  const auto freeform = testing::TestFreeform();
  const Rigid3d measurement_from_design = Misplacement(2, 1);
  const auto points = SampleMeasurement(freeform, measurement_from_design, 0.3, 41);
  LensRegistrationOptions o = StartNear(measurement_from_design);
  o.depth_buffer_stage = true;
  const RegistrationResult r = RegisterLens(freeform, points, o);
  ASSERT_EQ(r.stages.size(), 2u);
  ASSERT_EQ(r.stages[0].name, "depth buffer");
  double sq = 0;
  int n = 0;
  for (const Vec3& p : points) {
    const FootPoint f = freeform.Project(r.stages[0].design_from_measurement * p);
    if (!f.converged || !f.inside) continue;
    sq += f.signed_distance_mm * f.signed_distance_mm;
    ++n;
  }
  ASSERT_GT(n, 0);
  EXPECT_NEAR(r.stages[0].residual_rms_um, std::sqrt(sq / n) * 1e3, 1e-9);
}

// A large set's exact stage runs on every k-th point: the pose stays within the statistics of
// the fewer points, and the stride is exactly what ThinByStride makes.
TEST(RegisterLens, ThinsALargeSetForTheExactStage) {
  const auto freeform = testing::TestFreeform();
  const Rigid3d measurement_from_design = Misplacement(2, 1);
  const auto points = SampleMeasurement(freeform, measurement_from_design, 0.3, 41);
  LensRegistrationOptions o = StartNear(measurement_from_design);
  o.exact_max_points = int(points.size() / 3);
  const RegistrationResult thinned = RegisterLens(freeform, points, o);
  EXPECT_TRUE(thinned.converged);
  EXPECT_LT(
      testing::MaxErrorInSigmas(thinned.design_from_measurement, measurement_from_design.Inverse(),
                                thinned.standard_uncertainty),
      5.0)
      << thinned.BriefReport();
  size_t stride = 0;
  const std::vector<Vec3> every_kth = ThinByStride(points, points.size() / 3, &stride);
  EXPECT_EQ(stride, 4u);  // ceil(n / floor(n / 3)) for n not a multiple of 3
  EXPECT_EQ(every_kth.size(), (points.size() + 3) / 4);
  EXPECT_EQ(every_kth[1], points[4]);
  EXPECT_TRUE(ThinByStride(points, points.size(), &stride).empty());
  EXPECT_EQ(stride, 1u);
  EXPECT_TRUE(ThinByStride(points, 0).empty());  // 0 keeps all
  o.exact_max_points = -1;
  EXPECT_THROW(RegisterLens(freeform, points, o), InvalidInputError);
}

TEST(RegisterLens, InvalidInputThrows) {
  const auto sphere = testing::TestSphere();
  EXPECT_THROW(RegisterLens(sphere, {}, {}), InvalidInputError);
  LensRegistrationOptions o;
  o.exact.max_iterations = -1;
  EXPECT_THROW(RegisterLens(sphere, {Vec3::Zero()}, o), InvalidInputError);
}

}  // namespace
}  // namespace lensqc::registration
