// Prints foot-point throughput and tessellation figures of the sample designs. Not an assertion:
// run by hand (or scripts/bench.sh) and read the table. Pass "--quick" to skip the 0.001 mm level.
#include <cmath>
#include <cstdio>
#include <cstring>
#include <random>
#include <vector>

#include "core/log.h"
#include "core/timer.h"
#include "nurbs/sample_designs.h"

namespace {

using lensqc::nurbs::SampleDesignKind;

struct Case {
  const char* name;
  lensqc::nurbs::SampleDesignSpec spec;
};

std::vector<lensqc::Vec3> NearSurfaceQueries(const lensqc::ExactSurface& s, int n) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> pos(-34.0, 34.0), off(-0.05, 0.05);
  std::vector<lensqc::Vec3> out;
  while (static_cast<int>(out.size()) < n) {
    const lensqc::Vec2 xy(pos(rng), pos(rng));
    if (xy.norm() > 34.0) continue;
    // Surface parameters of the samples are close to (x, y): good enough to place a query.
    const lensqc::SurfacePoint p = s.Evaluate(s.Domain().Clamp(xy));
    out.push_back(p.position + off(rng) * p.normal);
  }
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  const bool quick = argc > 1 && std::strcmp(argv[1], "--quick") == 0;
  lensqc::SetLogLevel(lensqc::LogLevel::kWarning);
  std::vector<Case> cases(3);
  cases[0] = {"sphere R88.33", {}};
  cases[1] = {"toric 80/100", {}};
  cases[1].spec.kind = SampleDesignKind::kToric;
  cases[2] = {"PAL 5D add2", {}};
  cases[2].spec.kind = SampleDesignKind::kProgressive;

  std::printf("%-14s %-44s\n", "design", "surface");
  std::vector<std::shared_ptr<const lensqc::ExactSurface>> surfaces;
  for (const Case& c : cases) {
    lensqc::Timer t;
    surfaces.push_back(lensqc::nurbs::MakeSampleDesign(c.spec));
    std::printf("%-14s %s (built in %.3f s)\n", c.name, surfaces.back()->Describe().c_str(),
                t.Seconds());
  }

  std::printf("\nfoot points, queries within 0.05 mm of the surface, 70 mm blank\n");
  std::printf("%-14s %12s %14s %14s %10s\n", "design", "queries", "1 core /s", "ProjectAll /s",
              "max iter");
  for (size_t k = 0; k < cases.size(); ++k) {
    const auto queries = NearSurfaceQueries(*surfaces[k], 200000);
    lensqc::Timer t;
    int max_iter = 0;
    double sink = 0;
    for (const auto& q : queries) {
      const lensqc::FootPoint fp = surfaces[k]->Project(q);
      max_iter = std::max(max_iter, fp.iterations);
      sink += fp.signed_distance_mm;
    }
    const double one = queries.size() / t.Seconds();
    t.Restart();
    const auto all = surfaces[k]->ProjectAll(queries);
    const double par = queries.size() / t.Seconds();
    std::printf("%-14s %12zu %14.0f %14.0f %10d%s\n", cases[k].name, queries.size(), one, par,
                max_iter, sink == 12345.678 ? " " : "");
  }

  std::printf("\ntessellation (achieved chord measured at 7 points per triangle)\n");
  std::printf("%-14s %10s %12s %14s %10s\n", "design", "chord mm", "triangles", "achieved mm",
              "seconds");
  std::vector<double> chords = {0.1, 0.01, 0.001};
  if (quick) chords.pop_back();
  for (size_t k = 0; k < cases.size(); ++k)
    for (double chord : chords) {
      const lensqc::Tessellation tess = surfaces[k]->Tessellate(chord);
      std::printf("%-14s %10.3g %12zu %14.3e %10.3f\n", cases[k].name, chord,
                  tess.mesh.NumTriangles(), tess.achieved_chord_mm, tess.seconds);
    }
  return 0;
}
