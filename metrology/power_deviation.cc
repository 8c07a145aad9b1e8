#include "metrology/power_deviation.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <unordered_map>

#include "core/parallel.h"
#include "core/power.h"
#include "core/statistics.h"
#include "metrology/jet_curvature.h"

namespace lensqc::metrology {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The summary of one quantity's deviations at the sites.
PowerSummary Summarise(const std::vector<double>& v) {
  PowerSummary s;
  if (v.empty()) return s;
  double max_abs = 0, sum2 = 0, sum = 0;
  std::vector<double> a;
  a.reserve(v.size());
  for (double x : v) max_abs = std::max(max_abs, std::abs(x)), sum2 += x * x, sum += x,
                     a.push_back(std::abs(x));
  const double n = static_cast<double>(v.size());
  s.max_abs_dpt = max_abs;
  s.rms_dpt = std::sqrt(sum2 / n);
  s.mean_dpt = sum / n;
  s.p95_abs_dpt = Quantile(std::move(a), 0.95);
  return s;
}

}  // namespace

PowerSites BinPowerSites(const std::vector<Vec3>& points, double cell_mm) {
  PowerSites out;
  out.site_of.resize(points.size());
  std::unordered_map<int64_t, uint32_t> best;  // cell -> point nearest its centre
  std::vector<int64_t> key(points.size());
  for (uint32_t g = 0; g < points.size(); ++g) {
    const int64_t cx = static_cast<int64_t>(std::floor(points[g].x() / cell_mm));
    const int64_t cy = static_cast<int64_t>(std::floor(points[g].y() / cell_mm));
    key[g] = (cx << 32) ^ (cy & 0xffffffff);
    const Vec2 centre((static_cast<double>(cx) + 0.5) * cell_mm,
                      (static_cast<double>(cy) + 0.5) * cell_mm);
    auto [it, inserted] = best.try_emplace(key[g], g);
    if (!inserted && (points[g].head<2>() - centre).squaredNorm() <
                         (points[it->second].head<2>() - centre).squaredNorm())
      it->second = g;
  }
  for (const auto& [cell, g] : best) out.sites.push_back(g);
  std::sort(out.sites.begin(), out.sites.end());  // index order: independent of the hash map
  for (uint32_t q = 0; q < out.sites.size(); ++q) best[key[out.sites[q]]] = q;  // cell -> site
  for (uint32_t g = 0; g < points.size(); ++g) out.site_of[g] = best.at(key[g]);
  return out;
}

namespace {

// ComputePowerDeviation of the field's good points, whose surface points are `surface_design`
// (the field's own, or the noise-only pass's).
PowerField PowerDeviationOf(const ExactSurface& design, const DeviationField& field,
                            const std::vector<Vec3>& surface_design, const PowerOptions& options) {
  const size_t n = field.size();
  PowerField p;
  for (auto* v : {&p.design_mean_sphere_dpt, &p.design_cylinder_dpt,
                  &p.design_fitted_mean_sphere_dpt, &p.design_fitted_cylinder_dpt,
                  &p.measured_mean_sphere_dpt,
                  &p.measured_cylinder_dpt, &p.mean_sphere_deviation_dpt,
                  &p.cylinder_deviation_dpt, &p.j0_deviation_dpt, &p.j45_deviation_dpt})
    v->assign(n, kNaN);
  p.in_power_zone.assign(n, 0);
  // The fits use every good point (on the design, not an outlier), in or out of the aperture.
  std::vector<size_t> good_index;
  std::vector<Vec3> good_points, design_under;
  size_t good = 0;
  for (size_t i = 0; i < n; ++i) good += field.Good(i);
  good_index.reserve(good);
  good_points.reserve(good);
  design_under.reserve(good);
  double r_max = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!field.Good(i)) continue;
    good_index.push_back(i);
    good_points.push_back(surface_design[i]);
    design_under.push_back(field.feet[i].position);
    if (field.in_aperture[i]) r_max = std::max(r_max, surface_design[i].head<2>().norm());
  }
  if (good_points.empty()) return p;
  // Power deviation compares like with like: the same jet operator (same neighbourhoods, same
  // smoothing) on the measured points and on the exact design points under them, so the fit's
  // own smoothing of a fast-varying design (a progressive corridor's flanks) cancels and what
  // remains is the surface's error. The design map itself shows the analytic power.
  JetOptions jo;
  jo.k = options.jet_k;
  jo.towards = Vec3::UnitZ();
  jo.radius_mm = options.radius_mm;
  jo.max_points = std::max(jo.k, 150);
  const PowerSites sites = BinPowerSites(good_points, options.site_mm);
  p.sites = sites.sites.size();
  // One neighbourhood per site, chosen on the measured points, for both fits.
  PairedJets jets =
      JetCurvatureAtPaired(good_points, design_under, sites.sites, jo);
  const std::vector<SurfaceCurvature> measured = std::move(jets.first);
  const std::vector<SurfaceCurvature> design_jet = std::move(jets.second);
  // Per point (the design's exact curvature under each is an evaluation of the surface: in
  // parallel, each index written by one thread), then the zone in index order.
  ParallelFor(good_index.size(), [&](size_t begin, size_t end) {
    for (size_t g = begin; g < end; ++g) {
      const size_t i = good_index[g];
      const uint32_t q = sites.site_of[g];
      const double index = options.refractive_index;
      const SurfacePower pd = PowerFromCurvature(design.Curvature(field.feet[i].uv), index);
      const SurfacePower pm = PowerFromCurvature(measured[q], index);
      const SurfacePower pj = PowerFromCurvature(design_jet[q], index);
      p.design_mean_sphere_dpt[i] = pd.mean_sphere_dpt;
      p.design_cylinder_dpt[i] = pd.cylinder_dpt;
      p.design_fitted_mean_sphere_dpt[i] = pj.mean_sphere_dpt;
      p.design_fitted_cylinder_dpt[i] = pj.cylinder_dpt;
      p.measured_mean_sphere_dpt[i] = pm.mean_sphere_dpt;
      p.measured_cylinder_dpt[i] = pm.cylinder_dpt;
      p.mean_sphere_deviation_dpt[i] = pm.mean_sphere_dpt - pj.mean_sphere_dpt;
      const PowerError e = VectorDifference(ToPowerVector(pm), ToPowerVector(pj));
      p.j0_deviation_dpt[i] = e.delta.j0_dpt;
      p.j45_deviation_dpt[i] = e.delta.j45_dpt;
      p.cylinder_deviation_dpt[i] = e.cylinder_error_dpt;
    }
  });
  std::vector<double> ds, dc;
  for (size_t g = 0; g < good_index.size(); ++g) {
    const size_t i = good_index[g];
    if (sites.sites[sites.site_of[g]] == g && field.in_aperture[i] &&
        surface_design[i].head<2>().norm() <= options.zone_fraction * r_max &&
        std::isfinite(p.mean_sphere_deviation_dpt[i]) &&
        std::isfinite(p.cylinder_deviation_dpt[i])) {  // NaN: no jet fit (degenerate patch)
      p.in_power_zone[i] = 1;
      ds.push_back(p.mean_sphere_deviation_dpt[i]);
      dc.push_back(p.cylinder_deviation_dpt[i]);
      p.zone_positions.push_back(surface_design[i]);
    }
  }
  p.zone_mean_sphere_dpt = ds;
  p.stats.count = ds.size();
  p.stats.mean_sphere = Summarise(ds);
  p.stats.cylinder = Summarise(dc);
  return p;
}

}  // namespace

PowerField ComputePowerDeviation(const ExactSurface& design, const DeviationField& field,
                                 const PowerOptions& options) {
  return PowerDeviationOf(design, field, field.surface_design, options);
}

PowerStats NoiseOnlyPowerStats(const ExactSurface& design, const DeviationField& field,
                               const PowerOptions& options, double noise_um) {
  if (!(noise_um > 0) || !std::isfinite(noise_um)) return {};
  // Only the surface points change (the power reads no deviation): the field's foot points and
  // flags are its own, not a copy.
  std::vector<Vec3> noisy = field.surface_design;
  std::mt19937_64 rng(0x5eed);
  std::normal_distribution<double> gauss(0.0, noise_um);
  for (size_t i = 0; i < field.size(); ++i) {
    if (!std::isfinite(field.deviation_um[i])) continue;
    const double d = gauss(rng);
    noisy[i] = field.feet[i].position + d * 1e-3 * field.feet[i].normal;
  }
  return PowerDeviationOf(design, field, noisy, options).stats;
}

}  // namespace lensqc::metrology
