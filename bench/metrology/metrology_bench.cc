// Timings of the metrology pipeline on raster measurements of a 70 mm sphere (R = 88.33 mm):
// write + read an XYZ file, triangulate, jet-fit curvature. Prints a table; asserts nothing.
//   metrology_bench [max_points]   (default 1000000)
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <thread>

#include "common/analytic_surfaces.h"
#include "core/log.h"
#include "core/power.h"
#include "core/timer.h"
#include "metrology/jet_curvature.h"
#include "metrology/point_set_io.h"
#include "metrology/probe.h"
#include "metrology/synthetic_measurement.h"
#include "metrology/triangulate.h"

using namespace lensqc;

int main(int argc, char** argv) {
  SetLogLevel(LogLevel::kError);
  const double max_points = argc > 1 ? std::atof(argv[1]) : 1e6;
  const double diameter_mm = 70.0, radius_mm = 88.33;
  const testing::SphereSurface sphere(radius_mm, 40.0);
  const auto dir = std::filesystem::temp_directory_path() / "lensqc-metrology-bench";
  std::filesystem::create_directories(dir);
  std::printf("metrology bench: raster on a %.0f mm sphere R = %.2f mm, %u hardware threads\n",
              diameter_mm, radius_mm, std::thread::hardware_concurrency());
  std::printf("%9s %8s %9s %9s %9s %11s %9s %13s\n", "points", "step_mm", "gen_s", "write_s",
              "read_s", "triang_s", "jet_s", "sphere_err_D");
  for (double target : {1e3, 1e4, 1e5, 1e6}) {
    if (target > max_points) break;
    metrology::MeasurementSpec spec;
    spec.aperture_diameter_mm = diameter_mm;
    spec.raster_step_mm = std::sqrt(M_PI * 0.25 * diameter_mm * diameter_mm / target);
    spec.probe_radius_mm = 0.0;  // surface points directly: the bench times the algorithms
    Timer t;
    const metrology::SyntheticMeasurement m = metrology::GenerateMeasurement(sphere, spec);
    const double gen_s = t.Seconds();
    const auto path = dir / "bench.xyz";
    t.Restart();
    metrology::WriteXyz(m.centres, path);
    const double write_s = t.Seconds();
    t.Restart();
    const PointSet read = metrology::ReadPointSet(path);
    const double read_s = t.Seconds();
    t.Restart();
    const Mesh mesh = metrology::Triangulate(read);
    const double tri_s = t.Seconds();
    t.Restart();
    const std::vector<SurfaceCurvature> k = metrology::JetCurvature(read.points);
    const double jet_s = t.Seconds();
    // Largest mean-sphere error over the inner 90 % of the aperture, n = 1.53.
    double worst = 0;
    const double expected = 0.53 * 1000.0 / radius_mm;
    for (size_t i = 0; i < k.size(); ++i)
      if (read.points[i].head<2>().norm() <= 0.45 * diameter_mm)
        worst =
            std::max(worst, std::abs(PowerFromCurvature(k[i], 1.53).mean_sphere_dpt - expected));
    std::printf("%9zu %8.4f %9.3f %9.3f %9.3f %11.3f %9.3f %13.2e   (%zu triangles)\n", read.size(),
                spec.raster_step_mm, gen_s, write_s, read_s, tri_s, jet_s, worst,
                mesh.NumTriangles());
    std::fflush(stdout);
  }
  std::filesystem::remove_all(dir);
  return 0;
}
