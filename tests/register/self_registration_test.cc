// The paper's accuracy test (Labsik, Sturm & Greiner, section 4): a mesh registered with itself
// after a slight rotation and translation must come back with its largest vertex displacement
// below 0.004 % of its bounding-box diagonal (the paper's figure); we aim for 0.0005 %.
#include <gtest/gtest.h>

#include <cmath>
#include <iostream>

#include "core/errors.h"
#include "metrology/range_grid_ply.h"
#include "registration/scan_registration.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"
#include "height_field.h"
#include "stanford_data.h"

namespace lensqc {
namespace {

// A smooth, nowhere-symmetric height field over 80 x 60 mm at 0.5 mm steps.
Mesh Freeform() { return testing::HeightFieldMesh(testing::FreeformHeight, -40, 40, -30, 30, 0.5); }

// Registers `mesh` with a copy of itself moved by a slight rotation and translation; returns the
// largest vertex displacement as a percentage of the bounding-box diagonal.
double SelfRegistrationErrorPercent(const Mesh& mesh, const std::string& label) {
  render::EglContext context;
  render::DepthRenderer renderer(context);
  const double diagonal = mesh.Bounds().Diagonal();
  const Vec3 c = mesh.Bounds().Center();
  // moving = slight motion of the mesh: 1 deg about an oblique axis through its centre, and 0.5 %
  // of the diagonal; the truth is its inverse.
  const Eigen::Quaterniond q(Eigen::AngleAxisd(1.0 * M_PI / 180, Vec3(0.3, -0.8, 0.5).normalized()));
  const Rigid3d motion(q, c - q * c + 0.005 * diagonal * Vec3(0.6, 0.7, -0.4).normalized());
  Mesh moving = mesh;
  moving.Transform(motion);
  const Rigid3d truth = motion.Inverse();  // fixed_from_moving
  registration::ScanRegistrationOptions o;
  // All the centroids at the finest level, in 768 px images: the functional's own limit is
  // interpolating the depth images (0.00007 % / 0.0004 % at the default 512 px).
  o.levels = {{8, 5000}, {4, 20000}, {2, 200000}};
  o.pixels = 768;
  o.xtol_rotation_urad = 0.5;
  o.xtol_translation_spacings = 1e-4;
  o.max_evaluations_per_level = 1500;
  const registration::ScanRegistrationResult r =
      registration::RegisterScans(renderer, mesh, moving, Rigid3d(), o);
  double worst = 0;
  for (const Vec3& v : moving.vertices)
    worst = std::max(worst, (r.fixed_from_moving * v - truth * v).norm());
  const double percent = 100.0 * worst / diagonal;
  std::cout << label << ": " << mesh.NumTriangles() << " triangles, max vertex distance " << worst
            << " (" << percent << " % of the diagonal " << diagonal << "), " << r.evaluations
            << " evaluations, " << r.seconds << " s\n";
  return percent;
}

TEST(SelfRegistration, FreeformMeshComesBackWithinThePapersFigure) {
  try {
    render::EglContext probe;
  } catch (const RenderError& e) {
    GTEST_SKIP() << "no EGL context: " << e.what();
  }
  const double percent = SelfRegistrationErrorPercent(Freeform(), "freeform");
  EXPECT_LT(percent, 0.004);   // the paper's figure
  EXPECT_LT(percent, 0.0005);  // our aim
}

TEST(SelfRegistration, StanfordBunnyScanComesBackWithinThePapersFigure) {
  const std::filesystem::path data = testing::SharedDataDir();
  if (data.empty() || !std::filesystem::exists(data / "stanford_bunny_scans" / "bun000.ply"))
    GTEST_SKIP() << "Stanford scans not found (../shared/data is absent)";
  const std::filesystem::path dir = data / "stanford_bunny_scans";
  const Mesh bunny = metrology::ReadRangeGridPly(dir / "bun000.ply");
  const double percent = SelfRegistrationErrorPercent(bunny, "bun000");
  EXPECT_LT(percent, 0.004);
  EXPECT_LT(percent, 0.0005);
}

}  // namespace
}  // namespace lensqc
