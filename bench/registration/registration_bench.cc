// Prints, for closed-form lens designs and known misplacements: evaluations per level and
// optimiser of the depth-buffer stage, its time, and the accuracy of each stage against the ideal
// least-squares fit (the exact refinement started at the true transform). Error = change of each
// measured point's signed distance to the exact design, max and RMS over the points, in um.
//
//   registration_bench [--quick]
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "common/analytic_surfaces.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"
#include "registration/depth_registration.h"
#include "registration/exact_refinement.h"
#include "registration/initial_guess.h"
#include "registration/lens_registration.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"

namespace lensqc {
namespace {

using registration::OptimiserAlgorithm;

struct DistanceError {
  double max_um = 0, rms_um = 0;
};

DistanceError DistanceChange(const ExactSurface& design,
                             const std::vector<Vec3>& points,
                             const Rigid3d& a,
                             const Rigid3d& b) {
  DistanceError e;
  double sq = 0;
  for (const Vec3& p : points) {
    const double d =
        (design.Project(a * p).signed_distance_mm - design.Project(b * p).signed_distance_mm) * 1e3;
    e.max_um = std::max(e.max_um, std::abs(d));
    sq += d * d;
  }
  e.rms_um = std::sqrt(sq / double(points.size()));
  return e;
}

int Run(bool quick) {
  const testing::FreeformSurface freeform = testing::TestFreeform();
  const testing::ToricSurface toric = testing::TestToric();
  const testing::ConicAsphereSurface asphere = testing::TestAsphere();
  struct Design {
    const char* name;
    const testing::HeightFieldSurface* surface;
  };
  std::vector<Design> designs = {{"freeform", &freeform}, {"toric", &toric}};
  if (!quick) designs.push_back({"asphere", &asphere});

  std::unique_ptr<render::EglContext> context;
  std::unique_ptr<render::DepthRenderer> renderer;
  try {
    context = std::make_unique<render::EglContext>();
    renderer = std::make_unique<render::DepthRenderer>(*context);
    std::printf("renderer: %s (%s)\n", context->Info().gl_renderer.c_str(),
                context->Info().gl_version.c_str());
  } catch (const Error& e) {
    std::printf("no EGL renderer (%s): its depth-buffer rows skipped, the pipeline's depth stage "
                "drawn on the CPU\n", e.what());
  }

  const Rigid3d measurement_from_design = Rigid3d::FromAxisAngle(
      Vec3(0.3, -0.8, 0.5), 15 * M_PI / 180, 10 * Vec3(0.6, 0.7, -0.4).normalized());
  const Rigid3d truth = measurement_from_design.Inverse();
  struct Start {
    const char* name;
    Rigid3d offset;  // applied in the design frame on top of the truth
  };
  const std::vector<Start> starts = {
      {"0.5mm/1deg",
       Rigid3d::FromAxisAngle(Vec3(0.3, 1, 0.2), 1 * M_PI / 180, Vec3(0.3, -0.3, 0.25))},
      {"2mm/3deg",
       Rigid3d::FromAxisAngle(Vec3(-1, 0.4, 0.3), 3 * M_PI / 180, Vec3(-1.2, 1.2, 1.0))},
  };

  std::printf("\n%-9s %-11s %-10s %5s %-16s %8s %16s %16s %9s\n", "design", "start", "optimiser",
              "evals", "per level", "depth s", "depth err max/rms", "exact err max/rms", "exact s");
  for (const Design& d : designs) {
    const std::vector<Vec3> points =
        testing::SampleMeasurement(*d.surface, measurement_from_design, 0.3, 7);
    const registration::ExactRefinementResult ideal =
        registration::RefineExact(*d.surface, points, truth, {});
    for (const Start& s : starts) {
      if (!renderer) break;
      for (OptimiserAlgorithm algorithm : {OptimiserAlgorithm::kPraxis, OptimiserAlgorithm::kBobyqa,
                                           OptimiserAlgorithm::kNelderMead}) {
        registration::DepthRegistrationOptions o;
        o.optimiser.algorithm = algorithm;
        o.optimiser.bound_rotation_rad = 0.1;
        o.optimiser.bound_translation_mm = 3.0;
        o.optimiser.max_evaluations = 5000;
        const registration::DepthRegistrationResult r =
            registration::RegisterByDepthBuffer(renderer.get(), *d.surface, points, s.offset * truth, o);
        std::string per_level;
        for (const auto& level : r.levels)
          per_level += (per_level.empty() ? "" : "+") + std::to_string(level.evaluations);
        const DistanceError depth_error = DistanceChange(
            *d.surface, points, r.design_from_measurement, ideal.design_from_measurement);
        const registration::ExactRefinementResult exact =
            registration::RefineExact(*d.surface, points, r.design_from_measurement, {});
        const DistanceError exact_error = DistanceChange(
            *d.surface, points, exact.design_from_measurement, ideal.design_from_measurement);
        std::printf("%-9s %-11s %-10s %5d %-16s %8.3f %7.3f / %6.3f %7.4f / %6.4f %9.4f%s\n",
                    d.name, s.name, ToString(algorithm), r.evaluations, per_level.c_str(),
                    r.seconds, depth_error.max_um, depth_error.rms_um, exact_error.max_um,
                    exact_error.rms_um, exact.seconds,
                    r.converged ? "" : "  (depth stage not converged)");
      }
    }
    // The level details of one BOBYQA run (render cost, pixel size, chord).
    if (renderer && d.surface == &freeform) {
      const registration::DepthRegistrationResult r = registration::RegisterByDepthBuffer(
          renderer.get(), *d.surface, points, starts[0].offset * truth, {});
      for (size_t k = 0; k < r.levels.size(); ++k) {
        const auto& l = r.levels[k];
        std::printf(
            "  level %zu: chord %.4f mm (achieved %.4f), %zu triangles, %d px (%.3f mm), %d evals, "
            "rms %.3f um, tessellate+render %.3f s, optimise %.3f s (%.3f ms/eval)\n",
            k, l.chord_mm, l.achieved_chord_mm, l.triangles, l.pixels, l.pixel_mm, l.evaluations,
            l.rms_um, l.render_seconds, l.optimise_seconds,
            1e3 * l.optimise_seconds / std::max(1, l.evaluations));
      }
    }
    // The whole pipeline from 10 mm / 15 deg with the automatic initial guess.
    registration::LensRegistrationOptions lens;
    const registration::RegistrationResult full =
        registration::RegisterLens(*d.surface, points, lens, renderer.get());
    const DistanceError full_error = DistanceChange(
        *d.surface, points, full.design_from_measurement, ideal.design_from_measurement);
    std::printf("%-9s automatic guess + depth (%s) + exact: %.3f s total, error max %.4f / rms "
                "%.4f um\n",
                d.name, renderer ? "EGL" : "CPU", full.seconds, full_error.max_um,
                full_error.rms_um);
    for (const auto& stage : full.stages) {
      std::string per_level;
      for (int e : stage.evaluations_per_level)
        per_level += (per_level.empty() ? " (" : "+") + std::to_string(e);
      if (!per_level.empty()) per_level += ")";
      const DistanceError e = DistanceChange(*d.surface, points, stage.design_from_measurement,
                                             ideal.design_from_measurement);
      std::printf(
          "    %-17s %4d evals%s, %.4f s, exact rms %.3f um, error max %.3f / rms %.3f um\n",
          stage.name.c_str(), stage.evaluations, per_level.c_str(), stage.seconds,
          stage.residual_rms_um, e.max_um, e.rms_um);
    }
  }
  return 0;
}

}  // namespace
}  // namespace lensqc

int main(int argc, char** argv) {
  const bool quick = argc > 1 && std::strcmp(argv[1], "--quick") == 0;
  lensqc::SetLogLevel(lensqc::LogLevel::kWarning);
  try {
    return lensqc::Run(quick);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "registration_bench: %s\n", e.what());
    return 1;
  }
}
