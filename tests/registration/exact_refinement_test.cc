#include "registration/exact_refinement.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <iostream>
#include <limits>
#include <thread>

#include "core/errors.h"
#include "registration_test_util.h"
#include "test_util.h"

namespace lensqc::registration {
namespace {

using testing::Misplacement;
using testing::SampleMeasurement;

// Start a little off the truth (as after a depth-buffer stage or an initial guess).
Rigid3d Perturbed(const Rigid3d& design_from_measurement) {
  return Rigid3d::FromAxisAngle(Vec3(0.2, 1, 0.1), 0.004, Vec3(0.05, -0.08, 0.03)) *
         design_from_measurement;
}

TEST(RefineExact, RecoversTheFreeformPoseWithoutNoise) {
  const auto design = testing::TestFreeform();
  const Rigid3d measurement_from_design = Misplacement(15, 10);
  const auto points = SampleMeasurement(design, measurement_from_design, 0.0, 11);
  const Rigid3d truth = measurement_from_design.Inverse();
  const ExactRefinementResult r = RefineExact(design, points, Perturbed(truth), {});
  EXPECT_TRUE(r.converged) << r.message;
  EXPECT_TRUE(testing::PosesNear(r.design_from_measurement, truth, 0.01, 0.1));
  EXPECT_LT(r.residual_rms_um, 1e-3);
  EXPECT_EQ(r.points_used, r.points_total);
  EXPECT_TRUE(r.undetermined.empty());
  EXPECT_LT(r.iterations, 15);
}

// Seeds from a pass at a nearby pose (the deviation rounds' refit) start each search where the
// last ended: the same fit, with fewer Newton steps; a non-finite seed is no seed.
TEST(RefineExact, SeedsFromANearbyPoseGiveTheSameFit) {
  const auto design = testing::TestFreeform();
  const Rigid3d measurement_from_design = Misplacement(15, 10);
  const auto points = SampleMeasurement(design, measurement_from_design, 0.3, 12);
  const Rigid3d start = Perturbed(measurement_from_design.Inverse());
  ExactRefinementOptions o;
  o.robust_kernel = RobustKernel::kNone;
  std::vector<Vec2> seeds(points.size());
  for (size_t i = 0; i < points.size(); ++i) seeds[i] = design.Project(start * points[i]).uv;
  seeds[3] = Vec2::Constant(std::numeric_limits<double>::quiet_NaN());
  const ExactRefinementResult plain = RefineExact(design, points, start, o);
  const ExactRefinementResult seeded = RefineExact(design, points, start, o, &seeds);
  ASSERT_TRUE(plain.converged && seeded.converged) << plain.message << " / " << seeded.message;
  EXPECT_TRUE(testing::PosesNear(seeded.design_from_measurement, plain.design_from_measurement,
                                 1e-6, 1e-6));
  EXPECT_NEAR(seeded.residual_rms_um, plain.residual_rms_um, 1e-9);
}

// Steps on the foot points' tangent planes between projections (plane_steps) reach the fit that
// projecting at every step reaches, with half the projections or fewer (3 against 7 here), on a
// Huber fit of a noisy freeform with outliers (IRLS converges linearly, every step a projection
// before). Where the planes would slide along a held toric under tens of micrometres of form
// error, the contraction test stops them: RefineExactHold.HoldingRzTurnsTheAxisErrorIntoFormError.
TEST(RefineExact, StepsOnTangentPlanesReachTheSameFitWithFewerProjections) {
  const auto design = testing::TestFreeform();
  const Rigid3d measurement_from_design = Misplacement(15, 10);
  auto points = SampleMeasurement(design, measurement_from_design, 0.4, 13);
  for (size_t i = 0; i < points.size(); i += 7) points[i].z() += 0.004;  // outliers for Huber
  const Rigid3d start = Perturbed(measurement_from_design.Inverse());
  ExactRefinementOptions every;
  every.plane_steps = 0;
  const ExactRefinementResult projecting = RefineExact(design, points, start, every);
  const ExactRefinementResult planes = RefineExact(design, points, start, {});
  ASSERT_TRUE(projecting.converged && planes.converged)
      << projecting.message << " / " << planes.message;
  EXPECT_EQ(projecting.plane_steps, 0);
  EXPECT_GT(planes.plane_steps, 0);
  EXPECT_LE(2 * planes.iterations, projecting.iterations)
      << planes.iterations << " projections against " << projecting.iterations;
  // Both stop within their tolerances (1 nm, 0.01 urad) of the same fixed point.
  EXPECT_TRUE(testing::PosesNear(planes.design_from_measurement, projecting.design_from_measurement,
                                 0.005, 0.05));
  EXPECT_NEAR(planes.residual_rms_um, projecting.residual_rms_um, 1e-4);
  EXPECT_NEAR(planes.robust_scale_um, projecting.robust_scale_um, 1e-4);
  std::cout << "projections: " << projecting.iterations << " every step, " << planes.iterations
            << " with " << planes.plane_steps << " steps on planes\n";
  ExactRefinementOptions bad = every;
  bad.plane_steps = -1;
  EXPECT_THROW(bad.Validate(), InvalidInputError);
}

TEST(RefineExact, NoiseGivesResidualAndUncertaintyOfTheRightSize) {
  // Over many noise draws the scatter of the estimates matches the reported standard uncertainty.
  const auto design = testing::TestFreeform();
  const Rigid3d measurement_from_design = Misplacement(5, 3);
  const Rigid3d truth = measurement_from_design.Inverse();
  ExactRefinementOptions o;
  o.robust_kernel = RobustKernel::kNone;
  const int draws = 24;
  Vec6 sum_sq = Vec6::Zero(), reported = Vec6::Zero();
  for (int k = 0; k < draws; ++k) {
    const auto points = SampleMeasurement(design, measurement_from_design, 0.5, 100 + k);
    const ExactRefinementResult r = RefineExact(design, points, Perturbed(truth), o);
    ASSERT_TRUE(r.converged) << r.message;
    EXPECT_NEAR(r.residual_rms_um, 0.5, 0.05);
    EXPECT_NEAR(r.robust_scale_um, 0.5, 0.05);
    EXPECT_GT(r.eigenvalues[0] / r.eigenvalues[5], 1e-8);
    const Vec6 e = testing::PoseIncrement(r.design_from_measurement, truth);
    for (int i = 0; i < 6; ++i) sum_sq[i] += std::pow(e[i] * (i < 3 ? 1e6 : 1e3), 2);
    reported += r.standard_uncertainty / draws;
  }
  for (int i = 0; i < 6; ++i) {
    const double empirical = std::sqrt(sum_sq[i] / draws);
    ASSERT_TRUE(std::isfinite(reported[i])) << i;
    // 24 draws: the empirical standard deviation is good to about +-30 % (2 sigma).
    EXPECT_GT(empirical, 0.6 * reported[i]) << "DOF " << i;
    EXPECT_LT(empirical, 1.5 * reported[i]) << "DOF " << i;
  }
  // Piston (z) from ~2800 points with 0.5 um noise is known to ~0.01 um.
  EXPECT_LT(reported[5], 0.05);
}

TEST(RefineExact, SphereHasThreeUndeterminedRotationsAboutItsCentre) {
  const auto design = testing::TestSphere();
  const Rigid3d measurement_from_design = Misplacement(10, 5);
  const auto points = SampleMeasurement(design, measurement_from_design, 0.3, 13);
  const Rigid3d start = Perturbed(measurement_from_design.Inverse());
  const ExactRefinementResult r = RefineExact(design, points, start, {});
  EXPECT_TRUE(r.converged) << r.message;
  ASSERT_EQ(r.undetermined.size(), 3u);
  for (const UndeterminedDirection& d : r.undetermined) {
    EXPECT_TRUE(d.is_rotation) << d.description;
    // The axis passes through the centre (0, 0, -88).
    const Vec3 c(0, 0, -88);
    const Vec3 off =
        (c - d.axis_point_mm) - (c - d.axis_point_mm).dot(d.axis_direction) * d.axis_direction;
    EXPECT_LT(off.norm(), 1e-3) << d.description;
    EXPECT_LT(std::abs(d.pitch_mm_per_rad), 1e-3) << d.description;
    EXPECT_NE(d.description.find("rotation about an axis through"), std::string::npos);
  }
  // The fit is still right: the sphere's centre in the measurement is where it should be.
  const Vec3 centre_in_measurement = r.design_from_measurement.Inverse() * Vec3(0, 0, -88);
  EXPECT_LT((centre_in_measurement - measurement_from_design * Vec3(0, 0, -88)).norm(), 1e-4);
  EXPECT_NEAR(r.residual_rms_um, 0.3, 0.05);
  // The undetermined directions kept the start's values: the motion from the start to the result,
  // as a scaled 6-vector (L omega, t), has no component along them (to second order of the step).
  const Rigid3d moved = r.design_from_measurement * start.Inverse();
  const Eigen::AngleAxisd aa(moved.rotation);
  Vec6 delta;
  delta.head<3>() = aa.angle() * aa.axis() * r.characteristic_length_mm;
  delta.tail<3>() = moved.translation;
  for (const UndeterminedDirection& d : r.undetermined)
    EXPECT_LT(std::abs(d.direction_scaled.dot(delta)), 1e-3 * delta.norm()) << d.description;
  // Rotations and the lateral translations are undetermined; z (along the axis) is not.
  for (int i : {0, 1, 2, 3, 4}) EXPECT_TRUE(std::isinf(r.standard_uncertainty[i])) << i;
  EXPECT_TRUE(std::isfinite(r.standard_uncertainty[5]));
}

TEST(RefineExact, ToricHasOneUndeterminedRotationAboutTheTorusAxis) {
  const auto design = testing::TestToric();
  const Rigid3d measurement_from_design = Misplacement(8, 4);
  const auto points = SampleMeasurement(design, measurement_from_design, 0.3, 14);
  const ExactRefinementResult r =
      RefineExact(design, points, Perturbed(measurement_from_design.Inverse()), {});
  EXPECT_TRUE(r.converged) << r.message;
  ASSERT_EQ(r.undetermined.size(), 1u);
  const UndeterminedDirection& d = r.undetermined[0];
  EXPECT_TRUE(d.is_rotation);
  EXPECT_NEAR(std::abs(d.axis_direction.y()), 1.0, 1e-6) << d.description;
  EXPECT_LT((d.axis_point_mm - Vec3(0, 0, -100)).norm(), 1e-3) << d.description;
}

TEST(RefineExact, AsphereHasOneUndeterminedRotationAboutTheOpticalAxis) {
  const auto design = testing::TestAsphere();
  const Rigid3d measurement_from_design = Misplacement(8, 4);
  const auto points = SampleMeasurement(design, measurement_from_design, 0.3, 15);
  const ExactRefinementResult r =
      RefineExact(design, points, Perturbed(measurement_from_design.Inverse()), {});
  EXPECT_TRUE(r.converged) << r.message;
  ASSERT_EQ(r.undetermined.size(), 1u);
  const UndeterminedDirection& d = r.undetermined[0];
  EXPECT_NEAR(std::abs(d.axis_direction.z()), 1.0, 1e-6) << d.description;
  EXPECT_LT(d.axis_point_mm.norm(), 1e-3) << d.description;
  EXPECT_TRUE(std::isinf(r.standard_uncertainty[2]));
  EXPECT_TRUE(std::isfinite(r.standard_uncertainty[5]));
}

TEST(RefineExact, FreeformHasNoUndeterminedDirection) {
  const auto design = testing::TestFreeform();
  const Rigid3d measurement_from_design = Misplacement(8, 4);
  const auto points = SampleMeasurement(design, measurement_from_design, 0.3, 16);
  const ExactRefinementResult r =
      RefineExact(design, points, Perturbed(measurement_from_design.Inverse()), {});
  EXPECT_TRUE(r.converged) << r.message;
  EXPECT_TRUE(r.undetermined.empty());
}

TEST(RefineExact, TukeyRejectsADefectAndPointsOffTheFaceAreExcluded) {
  const auto design = testing::TestAsphere();
  const Rigid3d measurement_from_design = Misplacement(3, 2);
  auto points = SampleMeasurement(design, measurement_from_design, 0.3, 17);
  // A 20 um bump on 40 points and 10 points beyond the face's rim.
  for (int i = 0; i < 40; ++i) {
    Vec3& p = points[i * 7 + 100];
    p = measurement_from_design * (measurement_from_design.Inverse() * p + Vec3(0, 0, 0.02));
  }
  for (int i = 0; i < 10; ++i) {
    const double a = i * 0.6;
    const Vec2 uv(34.5 * std::cos(a), 34.5 * std::sin(a));
    points.push_back(measurement_from_design * design.Evaluate(uv).position);
  }
  ExactRefinementOptions o;
  o.robust_kernel = RobustKernel::kTukey;
  const Rigid3d truth = measurement_from_design.Inverse();
  const ExactRefinementResult r = RefineExact(design, points, Perturbed(truth), o);
  EXPECT_TRUE(r.converged) << r.message;
  EXPECT_EQ(r.points_outside, 10);
  EXPECT_EQ(r.points_zero_weight, 40);
  EXPECT_EQ(r.points_used, r.points_total - 50);
  EXPECT_LT(r.residual_rms_um, 0.4);
}

TEST(RefineExact, InvalidInputThrows) {
  const auto design = testing::TestSphere();
  EXPECT_THROW(RefineExact(design, {}, Rigid3d(), {}), InvalidInputError);
  ExactRefinementOptions o;
  o.undetermined_relative_eigenvalue = 0;
  EXPECT_THROW(RefineExact(design, {Vec3::Zero()}, Rigid3d(), o), InvalidInputError);
  EXPECT_THROW(ParseRobustKernel("cauchy", "--kernel"), InvalidInputError);
}

TEST(RefineExact, TooFewPointsIsAnOutcome) {
  const auto design = testing::TestSphere();
  const ExactRefinementResult r =
      RefineExact(design, {Vec3(100, 0, 0), Vec3(0, 100, 0)}, Rigid3d(), {});
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.points_used, 0);
  EXPECT_FALSE(r.message.empty());
}

// A sphere whose projection fails on every thread but the one that made it (as a design whose
// solver gives up would), to see where a worker thread's failure goes. The maker's thread waits
// in its first projection until another thread has failed, so that the failure is a worker's.
class FailingOffItsThread : public testing::SphereSurface {
 public:
  FailingOffItsThread() : SphereSurface(88.0, 33.0) {}
  FootPoint Project(const Vec3& query, const Vec2* seed) const override {
    if (std::this_thread::get_id() != maker_) {
      failed_ = true;
      throw SolverError("projection failed");
    }
    for (int ms = 0; !failed_ && ms < 5000; ++ms)
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    return SphereSurface::Project(query, seed);
  }

 private:
  std::thread::id maker_ = std::this_thread::get_id();
  mutable std::atomic<bool> failed_{false};
};

TEST(ProjectSeeded, AWorkersExceptionReachesTheCaller) {
  const FailingOffItsThread design;
  std::vector<Vec3> queries;
  for (int i = 0; i < 2000; ++i) queries.emplace_back(-20 + 40.0 * i / 1999, 0, 0);
  const std::vector<Vec2> seeds(queries.size(), Vec2::Zero());
  const std::vector<char> have_seed(queries.size(), 0);
  EXPECT_THROW(ProjectSeeded(design, queries, seeds, have_seed, 2), SolverError);
}

}  // namespace
}  // namespace lensqc::registration
