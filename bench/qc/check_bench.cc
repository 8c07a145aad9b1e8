// Where a check's time goes: runs the whole check (reading STEP, registration, deviation, power,
// writing report.png, result.json and deviations.csv) on the bundled samples and prints each
// stage's wall time. Run from the repository root:
//   build/bench/qc/check_bench [--runs N] [sample ...]     (default: pal pal-40k toric asphere)
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "core/log.h"
#include "core/timer.h"
#include "qc/check/check.h"

int main(int argc, char** argv) {
  using namespace lensqc;
  SetLogLevel(LogLevel::kWarning);
  int runs = 3;
  std::vector<std::string> samples;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--runs" && i + 1 < argc) runs = std::max(1, std::atoi(argv[++i]));
    else samples.push_back(a);
  }
  if (samples.empty()) samples = {"pal", "pal-40k", "toric", "asphere"};
  const std::filesystem::path out = std::filesystem::temp_directory_path() / "lensqc-check-bench";
  std::printf("best of %d runs per sample, seconds\n", runs);
  for (const std::string& name : samples) {
    qc::CheckOptions o;
    o.design_path = "samples/" + name + "/design.step";
    o.measured_path = "samples/" + name + "/measured.xyz";
    o.probe_radius_mm = 1.0;
    o.refractive_index = 1.53;
    std::map<std::string, double> best;
    std::vector<std::string> order;
    double best_total = 1e9, best_write = 1e9;
    size_t points = 0;
    for (int run = 0; run < runs; ++run) {
      const Timer t;
      const qc::CheckResult r = qc::RunCheck(o);
      const Timer w;
      qc::WriteCheckOutputs(r, out / name);
      const double write = w.Seconds(), total = t.Seconds();
      if (r.verdict == qc::Verdict::kError) {
        std::printf("%s: error: %s\n", name.c_str(), r.reason.c_str());
        break;
      }
      points = r.points_read;
      for (const auto& [stage, sec] : r.stage_seconds) {
        if (!best.count(stage)) order.push_back(stage), best[stage] = sec;
        best[stage] = std::min(best[stage], sec);
      }
      for (const auto& s : r.registration.stages) {
        const std::string key = "  registration: " + s.name;
        if (!best.count(key)) order.push_back(key), best[key] = s.seconds;
        best[key] = std::min(best[key], s.seconds);
      }
      best_total = std::min(best_total, total);
      best_write = std::min(best_write, write);
    }
    std::printf("\n%s (%zu points): end to end %.3f s\n", name.c_str(), points, best_total);
    for (const std::string& stage : order) std::printf("  %-34s %.3f\n", stage.c_str(), best[stage]);
    std::printf("  %-34s %.3f\n", "write report.png, json, csv", best_write);
  }
  return 0;
}
