#include "registration/optimiser.h"

#include <gtest/gtest.h>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc::registration {
namespace {

// A pose functional with a known minimum: the squared distances of a few lever points moved by the
// pose from where the true pose puts them (a well-conditioned rigid-body least-squares problem).
struct LeverFunctional {
  Rigid3d truth = Rigid3d::FromAxisAngle(Vec3(1, 2, -1), 0.02, Vec3(0.3, -0.2, 0.5));
  std::vector<Vec3> levers = {Vec3(30, 0, 0), Vec3(0, 30, 0), Vec3(-30, -30, -5), Vec3(0, 0, 10)};
  double operator()(const Vec6& p) const {
    const Rigid3d pose = PoseFromParams(p, Rigid3d());
    double f = 0;
    for (const Vec3& x : levers) f += (pose * x - truth * x).squaredNorm();
    return f;
  }
};

class OptimiserByAlgorithm : public ::testing::TestWithParam<OptimiserAlgorithm> {};

TEST_P(OptimiserByAlgorithm, FindsAKnownPose) {
  const LeverFunctional f;
  OptimiserOptions o;
  o.algorithm = GetParam();
  o.initial_step_rotation_rad = 0.01;
  o.initial_step_translation_mm = 0.1;
  o.xtol_rotation_urad = 0.01;
  o.xtol_translation_um = 0.01;
  o.max_evaluations = 20000;
  const OptimiserResult r = Minimise(std::cref(f), Vec6::Zero(), o);
  EXPECT_TRUE(IsConverged(r.termination)) << r.message;
  EXPECT_GT(r.evaluations, 10);
  EXPECT_EQ(r.initial_cost, f(Vec6::Zero()));
  EXPECT_LE(r.cost, f(r.x) + 1e-18);
  // Tolerances are 0.01 urad/um on the steps; the pose is good to well within 1 um / 1 urad.
  EXPECT_TRUE(testing::PosesNear(PoseFromParams(r.x, Rigid3d()), f.truth, 1.0, 5.0))
      << ToString(GetParam()) << " " << r.message;
}

INSTANTIATE_TEST_SUITE_P(All,
                         OptimiserByAlgorithm,
                         ::testing::Values(OptimiserAlgorithm::kPraxis,
                                           OptimiserAlgorithm::kBobyqa,
                                           OptimiserAlgorithm::kNelderMead),
                         [](const auto& info) { return std::string(ToString(info.param)); });

TEST(Optimiser, StopsAtMaxEvaluations) {
  const LeverFunctional f;
  OptimiserOptions o;
  o.max_evaluations = 25;
  const OptimiserResult r = Minimise(std::cref(f), Vec6::Zero(), o);
  EXPECT_EQ(r.termination, OptimiserTermination::kMaxEvaluations);
  EXPECT_FALSE(IsConverged(r.termination));
  EXPECT_EQ(r.evaluations, 25);
  EXPECT_LT(r.cost, r.initial_cost);
}

TEST(Optimiser, BobyqaStaysInsideItsBox) {
  const LeverFunctional f;
  OptimiserOptions o;
  o.algorithm = OptimiserAlgorithm::kBobyqa;
  o.bound_translation_mm = 0.25;  // the true shift (0.5 mm in z) is outside the box
  o.initial_step_translation_mm = 0.1;
  double worst = 0;
  const auto tracked = [&](const Vec6& p) {
    worst = std::max(worst, p.tail<3>().cwiseAbs().maxCoeff());
    return f(p);
  };
  const OptimiserResult r = Minimise(tracked, Vec6::Zero(), o);
  EXPECT_LE(worst, 0.25 + 1e-12);
  EXPECT_NEAR(r.x[5], 0.25, 1e-3);  // pinned at the bound
}

TEST(Optimiser, NonFiniteValuesAreTreatedAsWorst) {
  const LeverFunctional f;
  OptimiserOptions o;
  const auto holed = [&](const Vec6& p) { return p[3] > 0.35 ? std::nan("") : f(p); };
  const OptimiserResult r = Minimise(holed, Vec6::Zero(), o);
  EXPECT_TRUE(std::isfinite(r.cost));
  EXPECT_TRUE(IsConverged(r.termination)) << r.message;
}

TEST(OptimiserOptions, ValidateNamesTheField) {
  OptimiserOptions o;
  o.xtol_translation_um = 0;
  try {
    o.Validate();
    FAIL() << "expected InvalidInputError";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("xtol_translation_um"), std::string::npos);
  }
  OptimiserOptions b;
  b.algorithm = OptimiserAlgorithm::kBobyqa;
  b.bound_rotation_rad = 0;
  b.bound_translation_mm = 0;
  EXPECT_THROW(b.Validate(), InvalidInputError);
  b.algorithm = OptimiserAlgorithm::kPraxis;
  EXPECT_NO_THROW(b.Validate());
  EXPECT_THROW(ParseOptimiserAlgorithm("powell", "--optimiser"), InvalidInputError);
  EXPECT_EQ(ParseOptimiserAlgorithm("praxis", "x"), OptimiserAlgorithm::kPraxis);
}

}  // namespace
}  // namespace lensqc::registration
