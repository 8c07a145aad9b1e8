// Range-scan registration on the Stanford bunny and dragon scans: each pair started from
// Stanford's alignment perturbed by a known rotation and shift (and optionally from no prior pose),
// reporting rotation error, centroid displacement, evaluations and time. Figures only, no
// assertions. Usage:
//   register_bench [DATA_DIR] [--angle-deg A] [--shift-mm S] [--auto] [--pair N]
//                  [--trims S,S,..] [--samples N,N,..] [--pixels P] [--views N] [--verbose]
// DATA_DIR defaults to ../shared/data. Compare with bench/register/icp_open3d.py.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "core/log.h"
#include "core/process_heap.h"
#include "core/timer.h"
#include "metrology/range_grid_ply.h"
#include "register_pairs.h"
#include "registration/scan_registration.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"

using namespace lensqc;

int main(int argc, char** argv) {
  lensqc::UseHugePageHeap();  // as lensqc's main() does: the renders' memory stays mapped
  std::filesystem::path data = "../shared/data";
  double angle_deg = 5, shift_mm = 5;
  bool automatic = false;
  int only = -1;
  registration::ScanRegistrationOptions o;  // the defaults are the bench's configuration
  std::vector<double> trims, samples;
  auto list = [](const char* text) {
    std::vector<double> v;
    for (const char* p = text; *p;) {
      char* end = nullptr;
      v.push_back(std::strtod(p, &end));
      p = *end == ',' ? end + 1 : end;
      if (end == p && *p) break;
    }
    return v;
  };
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--angle-deg" && i + 1 < argc)
      angle_deg = std::atof(argv[++i]);
    else if (a == "--shift-mm" && i + 1 < argc)
      shift_mm = std::atof(argv[++i]);
    else if (a == "--auto")
      automatic = true;
    else if (a == "--pair" && i + 1 < argc)
      only = std::atoi(argv[++i]);
    else if (a == "--pixels" && i + 1 < argc)
      o.pixels = std::atoi(argv[++i]);
    else if (a == "--trims" && i + 1 < argc)
      trims = list(argv[++i]);
    else if (a == "--samples" && i + 1 < argc)
      samples = list(argv[++i]);
    else if (a == "--views" && i + 1 < argc)
      o.max_views = std::atoi(argv[++i]);
    else if (a == "--verbose")
      SetLogLevel(LogLevel::kDebug);
    else
      data = a;
  }
  if (!trims.empty() || !samples.empty()) {
    if (trims.size() != samples.size()) {
      std::fprintf(stderr, "register_bench: --trims and --samples need as many values\n");
      return 2;
    }
    o.levels.clear();
    for (size_t k = 0; k < trims.size(); ++k) o.levels.push_back({trims[k], int(samples[k])});
  }
  render::EglContext context;
  render::DepthRenderer renderer(context);
  std::printf("renderer: %s\n", context.Info().gl_renderer.c_str());
  std::printf("%-22s %8s %8s %8s %6s %7s %7s %6s\n", "pair", "rot_deg", "disp_mm", "seconds",
              "evals", "overlap", "rms_mm", "conv");
  const std::vector<testing::ScanPair> pairs = testing::StanfordPairs();
  for (size_t i = 0; i < pairs.size(); ++i) {
    if (only >= 0 && int(i) != only) continue;
    const testing::ScanPair& p = pairs[i];
    const Timer load;
    testing::LoadedPair lp = testing::LoadPair(data, p);
    const double load_s = load.Seconds();
    const Rigid3d start =
        automatic ? lp.truth
                  : testing::Perturb(lp.truth, lp.moving_centroid, angle_deg, shift_mm * 1e-3);
    const Timer t;
    int guess_evals = 0;
    Rigid3d init = start;
    if (automatic) {
      const registration::ScanInitialGuessResult g =
          registration::GuessScanPose(renderer, lp.fixed, lp.moving, o);
      init = g.fixed_from_moving;
      guess_evals = g.evaluations;
    }
    const registration::ScanRegistrationResult r =
        registration::RegisterScans(renderer, lp.fixed, lp.moving, init, o);
    const double s = t.Seconds();
    const testing::PoseError e =
        testing::ErrorOf(r.fixed_from_moving, lp.truth, lp.moving_centroid);
    std::printf("%-22s %8.3f %8.3f %8.3f %6d %7.3f %7.4f %6s  (load %.1f s)\n", p.label.c_str(),
                e.rotation_deg, e.displacement * 1e3, s, r.evaluations + guess_evals,
                r.overlap_fraction, r.residual_rms * 1e3, r.converged ? "yes" : "no", load_s);
    std::fflush(stdout);
  }
  return 0;
}
