// Registration accuracy on the NURBS sample designs (issue "registration by depth buffer"): from
// the automatic initial guess, 10 mm and 15 degrees off, with 0.5 um noise, the recovered pose
// must change no point's distance to the design by more than 2 um after the depth-buffer stage
// alone and 0.2 um after the exact refinement, compared with the ideal least-squares fit.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include "core/errors.h"
#include "metrology/synthetic_measurement.h"
#include "nurbs/sample_designs.h"
#include "qc/check/check.h"
#include "registration/exact_refinement.h"
#include "registration/lens_registration.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"

namespace lensqc {
namespace {

double MaxDistanceChangeUm(const ExactSurface& design, const std::vector<Vec3>& points,
                           const Rigid3d& a, const Rigid3d& b) {
  double worst = 0;
  for (const Vec3& p : points)
    worst = std::max(worst, std::abs(design.Project(a * p).signed_distance_mm -
                                     design.Project(b * p).signed_distance_mm) *
                                1e3);
  return worst;
}

class LensAccuracy : public ::testing::TestWithParam<nurbs::SampleDesignKind> {};

TEST_P(LensAccuracy, DepthStageWithin2umExactWithin0_2umOfTheIdealFit) {
  std::unique_ptr<render::EglContext> context;
  try {
    context = std::make_unique<render::EglContext>();
  } catch (const RenderError& e) {
    GTEST_SKIP() << "no EGL context on this machine: " << e.what();
  }
  render::DepthRenderer renderer(*context);
  nurbs::SampleDesignSpec spec;
  spec.kind = GetParam();
  spec.conic_constant = -0.5;
  spec.grid_step_mm = 1.0;
  const auto design = nurbs::MakeSampleDesign(spec);
  metrology::MeasurementSpec m;
  m.raster_step_mm = 1.0;
  m.aperture_diameter_mm = 60.0;
  m.probe_radius_mm = 0.0;
  m.noise_sigma_um = 0.5;
  m.seed = 21;
  m.measurement_from_design = Rigid3d::FromAxisAngle(Vec3(0.3, -0.8, 0.5), 15.0 * M_PI / 180,
                                                     10.0 * Vec3(0.6, 0.7, -0.4).normalized());
  const metrology::SyntheticMeasurement sm = metrology::GenerateMeasurement(*design, m);
  const std::vector<Vec3>& points = sm.centres.points;

  registration::ExactRefinementOptions lsq;
  lsq.robust_kernel = registration::RobustKernel::kNone;
  const auto ideal = registration::RefineExact(*design, points, sm.design_from_measurement, lsq);
  ASSERT_TRUE(ideal.converged);

  const registration::LensRegistrationOptions options = qc::DefaultCheckRegistration();
  const registration::RegistrationResult r =
      registration::RegisterLens(*design, points, options, &renderer);
  ASSERT_TRUE(r.converged) << r.BriefReport();
  const registration::RegistrationStage* depth = nullptr;
  for (const auto& s : r.stages)
    if (s.name == "depth buffer") depth = &s;
  ASSERT_NE(depth, nullptr) << r.BriefReport();
  const double depth_um =
      MaxDistanceChangeUm(*design, points, depth->design_from_measurement, ideal.design_from_measurement);
  const double exact_um =
      MaxDistanceChangeUm(*design, points, r.design_from_measurement, ideal.design_from_measurement);
  std::cout << nurbs::ToString(spec.kind) << ": depth-buffer stage alone " << depth_um
            << " um, after exact refinement " << exact_um << " um (max distance change vs ideal "
            << "fit); depth evaluations " << depth->evaluations << ", total " << r.seconds
            << " s\n";
  RecordProperty("depth_only_max_um", std::to_string(depth_um));
  RecordProperty("exact_max_um", std::to_string(exact_um));
  EXPECT_LT(depth_um, 2.0);
  EXPECT_LT(exact_um, 0.2);
}

INSTANTIATE_TEST_SUITE_P(Samples, LensAccuracy,
                         ::testing::Values(nurbs::SampleDesignKind::kProgressive,
                                           nurbs::SampleDesignKind::kToric,
                                           nurbs::SampleDesignKind::kAsphere),
                         [](const auto& info) { return nurbs::ToString(info.param); });

}  // namespace
}  // namespace lensqc
