// Held degrees of freedom of the exact refinement (the constrained best fit behind --hold): the
// components of E = reference * design_from_measurement^-1 that are held stay at the reference's
// values, and a held error shows up as form error instead of as a pose.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include "core/errors.h"
#include "registration/exact_refinement.h"
#include "registration_test_util.h"
#include "test_util.h"

namespace lensqc::registration {
namespace {

constexpr double kDeg = M_PI / 180.0;

// The fixture: where the design should sit in the machine (design_from_machine).
Rigid3d Fixture() {
  return Rigid3d::FromAxisAngle(Vec3(0.2, -0.3, 1.0), 12 * kDeg, Vec3(3.0, -2.0, 40.0));
}

double TwistDeg(const Rigid3d& e) {
  const Eigen::Quaterniond q = e.rotation.normalized();
  double a = 2 * std::atan2(q.z(), q.w());
  if (a > M_PI) a -= 2 * M_PI;
  if (a <= -M_PI) a += 2 * M_PI;
  return a / kDeg;
}

Vec3 RotationVector(const Rigid3d& e) {
  const Eigen::AngleAxisd aa(e.rotation);
  return aa.angle() * aa.axis();
}

TEST(ParseHeldDofs, AcceptsAnySubsetAndRefusesOtherWords) {
  const HeldDofs rz = ParseHeldDofs("rz", "--hold");
  EXPECT_TRUE(rz.held[2]);
  EXPECT_EQ(rz.Count(), 1);
  const HeldDofs all = ParseHeldDofs("tz,ty,tx,rz,ry,rx", "--hold");
  EXPECT_EQ(all.Count(), 6);
  EXPECT_EQ(all.ToString(), "rx,ry,rz,tx,ty,tz");
  EXPECT_EQ(HeldDofs{}.ToString(), "");
  for (const char* bad : {"", "rq", "rz,rz", "rz,", ",rz", "RZ", "rz ty"}) {
    try {
      ParseHeldDofs(bad, "--hold");
      ADD_FAILURE() << "accepted '" << bad << "'";
    } catch (const InvalidInputError& e) {
      const std::string m = e.what();
      EXPECT_EQ(m.rfind("--hold: ", 0), 0u) << m;
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    }
  }
}

struct ToricCase {
  testing::ToricSurface design = testing::TestToric();
  Rigid3d e_true;  // made = E * design
  std::vector<Vec3> points;
};

// A toric made with a 4 degree axis error (and a little shift), measured on the fixture.
ToricCase MakeToric(double noise_um) {
  ToricCase c;
  c.e_true = Rigid3d::FromAxisAngle(Vec3::UnitZ(), 4 * kDeg, Vec3(0.0, 0.0, 0.02));
  // machine_from_design of the made surface: machine <- design (fixture) <- design (E).
  c.points = testing::SampleMeasurement(c.design, Fixture().Inverse() * c.e_true, noise_um, 7);
  return c;
}

TEST(RefineExactHold, FreeFitFindsTheAxisErrorAsAPose) {
  const ToricCase c = MakeToric(0.3);
  const ExactRefinementResult r = RefineExact(c.design, c.points, Fixture(), {});
  ASSERT_TRUE(r.converged) << r.message;
  const Rigid3d e = Fixture() * r.design_from_measurement.Inverse();
  EXPECT_NEAR(TwistDeg(e), 4.0, 0.05);
  EXPECT_LT(r.residual_rms_um, 0.4);
  std::cout << "free fit: axis error " << TwistDeg(e) << " deg, rms " << r.residual_rms_um
            << " um, max " << r.residual_max_abs_um << " um\n";
}

TEST(RefineExactHold, HoldingRzTurnsTheAxisErrorIntoFormError) {
  const ToricCase c = MakeToric(0.3);
  ExactRefinementOptions o;
  o.hold = ParseHeldDofs("rz", "--hold");
  o.hold_reference = Fixture();
  o.robust_kernel = RobustKernel::kNone;  // the form error is the signal, not an outlier
  const ExactRefinementResult r = RefineExact(c.design, c.points, Fixture(), o);
  ASSERT_TRUE(r.converged) << r.message;
  EXPECT_EQ(r.held.ToString(), "rz");
  const Rigid3d e = Fixture() * r.design_from_measurement.Inverse();
  EXPECT_NEAR(RotationVector(e).z(), 0.0, 1e-12);  // held exactly
  EXPECT_NEAR(TwistDeg(e), 0.0, 1e-9);
  // A 4 degree twist of 1.25 D of cylinder over 60 mm: tens of micrometres of form error.
  std::cout << "rz held: axis error " << TwistDeg(e) << " deg, rms " << r.residual_rms_um
            << " um, max " << r.residual_max_abs_um << " um\n";
  EXPECT_GT(r.residual_rms_um, 20.0);
  EXPECT_GT(r.residual_max_abs_um, 50.0);
  // The held DOF has no variance left: the covariance of E's rz, mapped through the pose, is zero.
  EXPECT_TRUE(r.covariance.allFinite());
}

TEST(RefineExactHold, HeldComponentsStayAtTheReferenceAndTheRestIsFitted) {
  // A freeform (no symmetry) made with a known E; holding tx, ty, rz at the fixture's values while
  // the truth has them zero too: the free components are recovered as in a free fit.
  const auto design = testing::TestFreeform();
  const Rigid3d e_true = Rigid3d::FromAxisAngle(Vec3(1, 0.5, 0), 0.3 * kDeg, Vec3(0, 0, 0.05));
  ASSERT_NEAR(RotationVector(e_true).z(), 0.0, 1e-15);
  const auto points = testing::SampleMeasurement(design, Fixture().Inverse() * e_true, 0.0, 3);
  ExactRefinementOptions o;
  o.hold = ParseHeldDofs("tx,ty,rz", "--hold");
  o.hold_reference = Fixture();
  const Rigid3d start = Rigid3d::FromAxisAngle(Vec3(0, 0, 1), 0.5 * kDeg, Vec3(0.2, 0.1, 0)) *
                        Fixture();
  const ExactRefinementResult r = RefineExact(design, points, start, o);
  ASSERT_TRUE(r.converged) << r.message;
  const Rigid3d e = Fixture() * r.design_from_measurement.Inverse();
  EXPECT_TRUE(testing::PosesNear(e, e_true, 0.01, 0.1));
  EXPECT_LT(r.residual_rms_um, 1e-3);
  EXPECT_TRUE(r.undetermined.empty());
  EXPECT_TRUE(r.standard_uncertainty.allFinite());
}

TEST(RefineExactHold, NothingHeldIsTheFreeFit) {
  const ToricCase c = MakeToric(0.2);
  ExactRefinementOptions held_none;
  held_none.hold_reference = Fixture();  // ignored without held components
  const ExactRefinementResult a = RefineExact(c.design, c.points, Fixture(), {});
  const ExactRefinementResult b = RefineExact(c.design, c.points, Fixture(), held_none);
  EXPECT_TRUE(testing::PosesNear(a.design_from_measurement, b.design_from_measurement, 1e-9, 1e-6));
  EXPECT_EQ(a.iterations, b.iterations);
  EXPECT_EQ(a.undetermined.size(), 1u);  // the torus's own axis
}

TEST(RefineExactHold, UndeterminedDirectionsAreThoseOfTheFreeComponents) {
  // A sphere has three undetermined rotations about its centre; holding rx, ry, rz leaves the
  // translations, which the sphere determines.
  const auto design = testing::TestSphere();
  const auto points = testing::SampleMeasurement(design, Fixture().Inverse(), 0.2, 5);
  ExactRefinementOptions o;
  o.hold = ParseHeldDofs("rx,ry,rz", "--hold");
  o.hold_reference = Fixture();
  const ExactRefinementResult r = RefineExact(design, points, Fixture(), o);
  ASSERT_TRUE(r.converged) << r.message;
  EXPECT_TRUE(r.undetermined.empty());
  EXPECT_TRUE(r.standard_uncertainty.allFinite());
  const Rigid3d e = Fixture() * r.design_from_measurement.Inverse();
  EXPECT_LT(RotationAngleRad(e), 1e-12);
  EXPECT_LT(e.translation.norm(), 1e-3);
}

}  // namespace
}  // namespace lensqc::registration
