// Times the depth renderer on height-field grids of a spherical lens surface (R = 88 mm, 70 mm
// square): Render with read-back, Compare on the GPU (fixed image cached), and CompareReadback
// (the paper's read-back-and-sum-on-the-CPU), per grid size and viewport. Compare is timed with
// both GPU reductions (the renderer's automatic choice is printed). Prints a table.
//
// Usage: render_bench [--max-triangles N] [--seconds S]   (S: time spent per cell, default 0.3)
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"

namespace lensqc::render {
namespace {

constexpr double kRadius = 88.0;
constexpr double kHalf = 35.0;

Mesh LensGrid(int n) {
  Mesh mesh;
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) {
      const double x = -kHalf + 2 * kHalf * i / n, y = -kHalf + 2 * kHalf * j / n;
      mesh.vertices.emplace_back(x, y, std::sqrt(kRadius * kRadius - x * x - y * y) - kRadius);
    }
  auto at = [n](int i, int j) { return static_cast<uint32_t>(j * (n + 1) + i); };
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      mesh.triangles.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      mesh.triangles.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  return mesh;
}

// Milliseconds per call, the fastest of the timed calls: one warm-up call, then calls until
// `seconds` have passed (at least 3). The minimum, not the mean, because the machine is shared and
// other processes' load only ever adds time.
double MsPerCall(const std::function<void()>& call, double seconds) {
  call();
  int calls = 0;
  double best = std::numeric_limits<double>::infinity();
  const Timer total;
  while (calls < 3 || total.Seconds() < seconds) {
    const Timer one;
    call();
    best = std::min(best, one.Seconds());
    ++calls;
  }
  return 1e3 * best;
}

int Run(int argc, char** argv) {
  long max_triangles = 500000;
  double seconds = 0.3;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--max-triangles") && i + 1 < argc) {
      max_triangles = std::atol(argv[++i]);
    } else if (!std::strcmp(argv[i], "--seconds") && i + 1 < argc) {
      seconds = std::atof(argv[++i]);
    } else {
      std::fprintf(stderr, "usage: render_bench [--max-triangles N] [--seconds S]\n");
      return 2;
    }
  }
  SetLogLevel(LogLevel::kWarning);
  EglContext context;
  DepthRenderer renderer(context);
  DepthRendererOptions other_options;
  other_options.reduction = renderer.Reduction() == DepthReduction::kWorkgroupTree
                                ? DepthReduction::kPerInvocation
                                : DepthReduction::kWorkgroupTree;
  DepthRenderer other(context, other_options);
  const EglContextInfo& info = context.Info();
  std::printf("renderer: %s, %s (platform %s); automatic reduction: %s\n\n",
              info.gl_renderer.c_str(), info.gl_version.c_str(), ToString(info.platform),
              ToString(renderer.Reduction()));
  std::printf(
      "| triangles | viewport | upload ms | fixed render ms | Render+readback ms | "
      "us/triangle | GPU Compare ms | GPU Compare (%s) ms | CompareReadback ms | "
      "overlap px |\n",
      ToString(other.Reduction()));
  std::printf("|---|---|---|---|---|---|---|---|---|---|\n");

  const Rigid3d world_from_moving =
      Rigid3d::FromAxisAngle(Vec3(1, 0.3, 0), 0.002, Vec3(0.02, -0.01, 0.005));
  for (int n : {32, 100, 224, 500}) {
    if (2L * n * n > max_triangles) break;
    const Mesh grid = LensGrid(n);
    const Timer upload_timer;
    const MeshHandle fixed = renderer.Upload(grid);
    const MeshHandle moving = renderer.Upload(grid);
    const double upload_ms = 0.5e3 * upload_timer.Seconds();
    const MeshHandle other_fixed = other.Upload(grid);
    const MeshHandle other_moving = other.Upload(grid);
    Aabb box = grid.Bounds();
    for (int pixels : {128, 256, 512}) {
      const View view = OrthographicViewAlong(box, Vec3(0, 0, -1), pixels, 0.5);
      const Timer fixed_timer;
      renderer.Render(fixed, Rigid3d(), view);
      const double fixed_ms = 1e3 * fixed_timer.Seconds();
      const double render_ms =
          MsPerCall([&] { renderer.Render(moving, world_from_moving, view); }, seconds);
      DepthComparison last;
      const double compare_ms = MsPerCall(
          [&] { last = renderer.Compare(fixed, Rigid3d(), moving, world_from_moving, view); },
          seconds);
      const double other_ms = MsPerCall(
          [&] { other.Compare(other_fixed, Rigid3d(), other_moving, world_from_moving, view); },
          seconds);
      const double readback_ms = MsPerCall(
          [&] { renderer.CompareReadback(fixed, Rigid3d(), moving, world_from_moving, view); },
          seconds);
      std::printf("| %zu | %d^2 | %.1f | %.2f | %.2f | %.3f | %.2f | %.2f | %.2f | %ld |\n",
                  grid.NumTriangles(), pixels, upload_ms, fixed_ms, render_ms,
                  1e3 * render_ms / grid.NumTriangles(), compare_ms, other_ms, readback_ms,
                  static_cast<long>(last.overlap_count));
      std::fflush(stdout);
    }
    renderer.Release(fixed);
    renderer.Release(moving);
    other.Release(other_fixed);
    other.Release(other_moving);
  }
  return 0;
}

}  // namespace
}  // namespace lensqc::render

int main(int argc, char** argv) {
  try {
    return lensqc::render::Run(argc, argv);
  } catch (const lensqc::Error& e) {
    std::fprintf(stderr, "render_bench: %s\n", e.what());
    return 1;
  }
}
