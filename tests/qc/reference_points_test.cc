// Known answers of the power at the reference points: lenses made from a sample design with a
// known power change, measured on a raster with a known noise. The "design points under" the
// measured points are the design's closed form vertically below them (x, y, z_design(x, y)):
// the same operator runs on both sets, which is what the check's foot points give too (a few um
// apart from these on a lens of slope <= 0.3).
#include "qc/lens/reference_points.h"
#include "qc/check/figures.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <random>

#include "core/errors.h"
#include "nurbs/sample_designs.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {

using nurbs::SampleDesignKind;
using nurbs::SampleDesignSpec;
using nurbs::SampleDesignZ;

constexpr double kIndex = 1.53;

struct MadeLens {
  std::shared_ptr<const ExactSurface> design;
  std::vector<Vec3> measured, under;
  PointPowerInput Input() const { return PointPowerInput{&measured, &under, design.get(), kIndex}; }
};

// A raster of `spacing_mm` within `radius_mm`: measured z = made(x, y) + N(0, noise_um), the design
// point under it at z_design(x, y).
MadeLens Make(const SampleDesignSpec& spec,
              const std::function<double(double, double)>& made,
              double noise_um,
              unsigned seed,
              double spacing_mm = 0.5,
              double radius_mm = 30.0) {
  MadeLens lens;
  lens.design = nurbs::MakeSampleDesign(spec);
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_um * 1e-3);
  const int n = static_cast<int>(radius_mm / spacing_mm);
  for (int i = -n; i <= n; ++i)
    for (int j = -n; j <= n; ++j) {
      const double x = i * spacing_mm, y = j * spacing_mm;
      if (std::hypot(x, y) > radius_mm) continue;
      lens.measured.emplace_back(x, y, made(x, y) + noise(rng));
      lens.under.emplace_back(x, y, SampleDesignZ(spec, x, y));
    }
  return lens;
}

SampleDesignSpec Progressive() {
  SampleDesignSpec s;
  s.kind = SampleDesignKind::kProgressive;
  s.refractive_index = kIndex;
  return s;  // base 5 D, add 2 D, fitting cross at y = 4, full add at y = -14
}

// Reference points of the sample progressive: DRP 4 mm above the fitting cross, NRP where the
// full addition is reached.
ReferencePoints PalPoints() {
  ReferencePoints p;
  p.fc_mm = Vec2(0, 4);
  p.drp_mm = Vec2(0, 8);
  p.nrp_mm = Vec2(0, -14);
  p.prp_mm = Vec2(0, 0);
  return p;
}

// C2 radial window: 1 within r1, 0 beyond r2.
double Window(double r, double r1, double r2) {
  if (r <= r1) return 1.0;
  if (r >= r2) return 0.0;
  const double t = (r2 - r) / (r2 - r1);
  return t * t * t * (10 - 15 * t + 6 * t * t);
}

// Mean curvature (1/mm, convex seen from +z positive) of a height field by central differences.
double MeanCurvature(const std::function<double(double, double)>& z, double x, double y) {
  const double h = 1e-3;
  const double zx = (z(x + h, y) - z(x - h, y)) / (2 * h);
  const double zy = (z(x, y + h) - z(x, y - h)) / (2 * h);
  const double zxx = (z(x + h, y) - 2 * z(x, y) + z(x - h, y)) / (h * h);
  const double zyy = (z(x, y + h) - 2 * z(x, y) + z(x, y - h)) / (h * h);
  const double zxy =
      (z(x + h, y + h) - z(x + h, y - h) - z(x - h, y + h) + z(x - h, y - h)) / (4 * h * h);
  const double g = 1 + zx * zx + zy * zy;
  return -((1 + zy * zy) * zxx - 2 * zx * zy * zxy + (1 + zx * zx) * zyy) / (2 * std::pow(g, 1.5));
}

const Criterion* Find(const ReferencePowerResult& r, const std::string& name) {
  for (const Criterion& c : r.criteria)
    if (c.name == name) return &c;
  return nullptr;
}
const PointPower* FindPoint(const ReferencePowerResult& r, const std::string& name) {
  for (const PointPower& p : r.points)
    if (p.name == name) return &p;
  return nullptr;
}

// Per-site errors on a grid over the lens, one fit per site (what the check's power sites give),
// and twice the median of the sites' own u as the guard bands.
SiteErrors Sites(const MadeLens& lens,
                 double spacing_mm,
                 double radius_mm,
                 const ReferencePowerOptions& options) {
  SiteErrors s;
  std::vector<double> um, uc;
  const int n = static_cast<int>(radius_mm / spacing_mm);
  for (int i = -n; i <= n; ++i)
    for (int j = -n; j <= n; ++j) {
      const Vec2 xy(i * spacing_mm, j * spacing_mm);
      if (xy.norm() > radius_mm) continue;
      const PointPower p = PowerAtPoint("site", xy, lens.Input(), options);
      if (!p.fitted) continue;
      s.xy_mm.push_back(xy);
      s.mean_sphere_error_dpt.push_back(p.error.delta.m_dpt);
      s.j0_error_dpt.push_back(p.error.delta.j0_dpt);
      s.j45_error_dpt.push_back(p.error.delta.j45_dpt);
      um.push_back(p.u_mean_sphere_dpt);
      uc.push_back(p.u_cylinder_error_dpt);
    }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  s.mean_sphere_uncertainty_dpt = 2 * median(um);
  s.cylinder_uncertainty_dpt = 2 * median(uc);
  return s;
}

TEST(ReferencePower, ExactDesignHasNoErrorAndTheAnalyticPower) {
  SampleDesignSpec spec;  // sphere R 88.33
  const MadeLens lens = Make(
      spec, [&](double x, double y) { return SampleDesignZ(spec, x, y); }, 0.0, 1);
  ReferencePowerOptions o;
  const PointPower p = PowerAtPoint("PRP", Vec2(10, -5), lens.Input(), o);
  ASSERT_TRUE(p.fitted) << p.note;
  EXPECT_NEAR(p.design.mean_sphere_dpt, 530.0 / 88.33, 1e-3);
  EXPECT_NEAR(p.design.cylinder_dpt, 0.0, 1e-3);
  EXPECT_NEAR(p.error.mean_sphere_error_dpt, 0.0, 1e-6);
  EXPECT_NEAR(p.error.cylinder_error_dpt, 0.0, 1e-6);
  EXPECT_NEAR(p.measured.mean_sphere_dpt, p.design.mean_sphere_dpt, 1e-6);
  EXPECT_GT(p.count, 185u);  // pi 4^2 / 0.25 = 201
  EXPECT_LT(p.count, 215u);
}

// A progressive made with its addition off by 0.15 D and by 0.04 D: a paraboloid term
// -(c/2) rho^2 about the NRP (exactly a quadric within 8 mm of it, so over the NRP's circle and
// zone, windowed to nothing by 14 mm, clear of the DRP's circle and zone 22 mm away), every form
// criterion off (there are none here).
void CheckAddition(double add_error_dpt, double noise_um, Verdict expected) {
  const SampleDesignSpec spec = Progressive();
  const ReferencePoints points = PalPoints();
  const Vec2 nrp = *points.nrp_mm;
  const double c = add_error_dpt / (1000 * (kIndex - 1));  // 1/mm
  auto made = [&](double x, double y) {
    const double r2 = (Vec2(x, y) - nrp).squaredNorm();
    return SampleDesignZ(spec, x, y) - 0.5 * c * r2 * Window(std::sqrt(r2), 8, 14);
  };
  const MadeLens lens = Make(spec, made, noise_um, 14);
  ReferencePowerOptions o;
  o.lens_type = LensType::kProgressive;
  const ReferencePowerResult r = EvaluateReferencePoints(points, lens.Input(), {}, o);
  // The truth: the made surface's analytic mean-sphere change at the NRP (the slope there makes
  // it differ from (n - 1) c by ~1 %), none at the DRP.
  auto design = [&](double x, double y) { return SampleDesignZ(spec, x, y); };
  const double truth =
      1000 * (kIndex - 1) *
      (MeanCurvature(made, nrp.x(), nrp.y()) - MeanCurvature(design, nrp.x(), nrp.y()));
  std::printf(
      "addition off by %.2f D, noise %.2f um: analytic %.4f D, measured %.4f D "
      "(u %.4f D)\n",
      add_error_dpt, noise_um, truth, r.addition_error_dpt, r.u_addition_error_dpt);
  EXPECT_NEAR(r.addition_error_dpt, add_error_dpt, 0.02);
  // Noise-free the fit follows the truth to 2 mD; with noise within 3 u of it.
  EXPECT_NEAR(r.addition_error_dpt, truth, std::max(0.002, 3 * r.u_addition_error_dpt));
  EXPECT_NEAR(r.design_addition_dpt, 2.00, 0.005);  // the sample design's add, exact at y_near
  const Criterion* add = Find(r, "addition_error_dpt");
  ASSERT_NE(add, nullptr);
  EXPECT_DOUBLE_EQ(add->limit, 0.12);  // ANSI Z80.1 progressive, addition up to 4 D
  EXPECT_EQ(add->verdict, expected) << Describe(*add);
  const Criterion* drp = Find(r, "DRP.mean_sphere_error_dpt");
  ASSERT_NE(drp, nullptr);
  EXPECT_EQ(drp->verdict, Verdict::kPass) << Describe(*drp);
  EXPECT_DOUBLE_EQ(drp->limit, 0.16);  // progressive sphere up to 8 D
  // Progressive: sphere, cylinder and axis at the DRP only, no axis below 0.12 D of cylinder.
  EXPECT_EQ(Find(r, "NRP.mean_sphere_error_dpt"), nullptr);
  EXPECT_EQ(Find(r, "FC.mean_sphere_error_dpt"), nullptr);
  ASSERT_EQ(r.points.size(), 4u);
  EXPECT_EQ(r.points[0].name, "DRP");
  EXPECT_EQ(r.points[3].name, "FC");
}

// 0.05 um of probe noise on a 0.5 mm raster: u of the addition about 0.004 D.
TEST(ReferencePower, AdditionOffBy0_15DioptresFails) {
  CheckAddition(0.15, 0.0, Verdict::kFail);
  CheckAddition(0.15, 0.05, Verdict::kFail);
}
TEST(ReferencePower, AdditionOffBy0_04DioptresPasses) {
  CheckAddition(0.04, 0.0, Verdict::kPass);
  CheckAddition(0.04, 0.05, Verdict::kPass);
}

// A toric made with its axis rotated: the axis error at the PRP and the vector cylinder error
// 2 C sin(rotation).
void CheckRotatedToric(double rotation_deg, double noise_um, Verdict expected) {
  SampleDesignSpec spec;
  spec.kind = SampleDesignKind::kToric;  // R 80 along x, 100 along y: C = 1.325 D, axis 90
  SampleDesignSpec made_spec = spec;
  made_spec.axis_deg = rotation_deg;
  const MadeLens lens = Make(
      spec, [&](double x, double y) { return SampleDesignZ(made_spec, x, y); }, noise_um, 7);
  ReferencePoints points;
  points.prp_mm = Vec2(0, 0);
  ReferencePowerOptions o;  // single vision, ANSI
  const ReferencePowerResult r = EvaluateReferencePoints(points, lens.Input(), {}, o);
  const PointPower& p = r.points.at(0);
  ASSERT_TRUE(p.fitted) << p.note;
  const double c = 1000 * (kIndex - 1) * (1 / 80.0 - 1 / 100.0);
  std::printf(
      "toric rotated %.1f deg, noise %.2f um: axis error %.3f deg (u %.3f), cylinder error %.4f D "
      "(expected %.4f)\n",
      rotation_deg, noise_um, p.axis_error_deg, p.u_axis_error_deg, p.error.cylinder_error_dpt,
      2 * c * std::sin(rotation_deg * M_PI / 180));
  EXPECT_NEAR(p.design.cylinder_dpt, c, 1e-3);
  EXPECT_NEAR(p.design.axis_deg, 90.0, 1e-6);
  // Noise-free to 0.02 deg and 1 mD; with noise within 3 u.
  const double u_axis = std::max(0.02, 3 * p.u_axis_error_deg);
  const double u_power = std::max(0.001, 3 * p.u_cylinder_error_dpt);
  EXPECT_NEAR(p.axis_error_deg, rotation_deg, u_axis);
  EXPECT_NEAR(p.measured.axis_deg, 90.0 + rotation_deg, u_axis);
  EXPECT_NEAR(p.error.cylinder_error_dpt, 2 * c * std::sin(rotation_deg * M_PI / 180), u_power);
  EXPECT_NEAR(p.error.mean_sphere_error_dpt, 0.0, std::max(0.001, 3 * p.u_mean_sphere_dpt));
  const Criterion* axis = Find(r, "PRP.axis_error_deg");
  ASSERT_NE(axis, nullptr);
  EXPECT_DOUBLE_EQ(axis->limit, 3.0);  // ANSI: cylinder 0.75 to 1.50 D
  EXPECT_EQ(axis->verdict, expected) << Describe(*axis);
  const Criterion* cyl = Find(r, "PRP.cylinder_error_dpt");
  ASSERT_NE(cyl, nullptr);
  EXPECT_DOUBLE_EQ(cyl->limit, 0.13);
  EXPECT_EQ(cyl->verdict, expected) << Describe(*cyl);
}

TEST(ReferencePower, ToricAxisRotated4DegreesFailsAtThePrp) {
  CheckRotatedToric(4.0, 0.0, Verdict::kFail);
  CheckRotatedToric(4.0, 0.05, Verdict::kFail);
}
TEST(ReferencePower, ToricAxisRotated1_5DegreesPassesAtThePrp) {
  CheckRotatedToric(1.5, 0.0, Verdict::kPass);
  CheckRotatedToric(1.5, 0.05, Verdict::kPass);
}

// A progressive with a 6 um bump (sigma 2 mm) in the distance zone: the whole-lens P95 of
// |mean-sphere error| stays below the check's 0.25 D, the DRP zone criterion fails.
TEST(ReferencePower, DistanceZoneBumpFailsTheZoneWhileTheWholeLensP95Passes) {
  const SampleDesignSpec spec = Progressive();
  const Vec2 bump(2, 11);  // 3.6 mm from the DRP
  auto made = [&](double x, double y) {
    return SampleDesignZ(spec, x, y) +
           6e-3 * std::exp(-(Vec2(x, y) - bump).squaredNorm() / (2 * 2.0 * 2.0));
  };
  const MadeLens lens = Make(spec, made, 0.1, 21);
  ReferencePowerOptions o;
  o.lens_type = LensType::kProgressive;
  SiteErrors sites = Sites(lens, 1.0, 27.0, o);  // the inner 90 % of the 30 mm radius
  const double site_u = sites.mean_sphere_uncertainty_dpt;
  sites.mean_sphere_uncertainty_dpt = sites.cylinder_uncertainty_dpt = std::nan("");
  std::vector<double> abs_ds;
  for (double v : sites.mean_sphere_error_dpt) abs_ds.push_back(std::abs(v));
  std::sort(abs_ds.begin(), abs_ds.end());
  const double p95 = abs_ds[static_cast<size_t>(std::ceil(0.95 * abs_ds.size())) - 1];
  const ReferencePowerResult r = EvaluateReferencePoints(PalPoints(), lens.Input(), sites, o);
  ASSERT_EQ(r.zones.size(), 2u);
  const ZoneErrors& z = r.zones[0];
  std::printf(
      "bump: whole-lens P95 |dS| %.3f D over %zu sites; DRP zone max |dS| %.3f D at "
      "(%.0f, %.0f) over %zu sites, max vector dC %.3f D; DRP point dS %.3f D\n",
      p95, abs_ds.size(), z.max_abs_mean_sphere_error_dpt, z.max_mean_sphere_at_mm.x(),
      z.max_mean_sphere_at_mm.y(), z.count, z.max_cylinder_error_dpt,
      FindPoint(r, "DRP")->error.mean_sphere_error_dpt);
  EXPECT_LT(p95, 0.25 - site_u);  // the whole-lens criterion passes
  // The 4 mm operator smooths the bump's 0.8 D peak curvature to about 0.32 D: still twice the
  // zone's limit.
  EXPECT_GT(z.max_abs_mean_sphere_error_dpt, 0.25);
  EXPECT_LT((z.max_mean_sphere_at_mm - bump).norm(), 1.5);
  EXPECT_EQ(z.count, 81u);  // 1 mm sites within 5 mm
  const Criterion* zs = Find(r, "DRP.zone_mean_sphere_error_dpt");
  ASSERT_NE(zs, nullptr);
  EXPECT_EQ(zs->verdict, Verdict::kFail) << Describe(*zs);
  EXPECT_EQ(zs->min_count, 20u);
  // Its guard band is the DRP fit's 2u; the bump's flank in the DRP's circle, which a quadric
  // cannot follow, makes it larger than the sites' median (the residuals count it as noise).
  EXPECT_DOUBLE_EQ(zs->uncertainty, 2 * FindPoint(r, "DRP")->u_mean_sphere_dpt);
  EXPECT_GT(zs->uncertainty, 0.5 * site_u);
  // The near zone is untouched.
  const Criterion* ns = Find(r, "NRP.zone_mean_sphere_error_dpt");
  ASSERT_NE(ns, nullptr);
  EXPECT_EQ(ns->verdict, Verdict::kPass) << Describe(*ns);
}

// Noise only: the power-vector errors average to zero over independent circles, and the DRP's
// cylinder error is within its own guard band; the difference of magnitudes is biased.
TEST(ReferencePower, NoiseOnlyLensShowsNoCylinderBias) {
  SampleDesignSpec spec;  // sphere: the case where a difference of magnitudes misleads most
  const MadeLens lens = Make(
      spec, [&](double x, double y) { return SampleDesignZ(spec, x, y); }, 0.3, 99);
  ReferencePowerOptions o;
  double sum_m = 0, sum_j0 = 0, sum_j45 = 0, sum_mag = 0, ss_j0 = 0, sum_u = 0;
  int n = 0;
  for (int i = -5; i <= 5; ++i)
    for (int j = -5; j <= 5; ++j) {  // circles 5 mm apart: independent noise
      const Vec2 xy(5.0 * i, 5.0 * j);
      if (xy.norm() > 27) continue;
      const PointPower p = PowerAtPoint("site", xy, lens.Input(), o);
      ASSERT_TRUE(p.fitted);
      sum_m += p.error.delta.m_dpt;
      sum_j0 += p.error.delta.j0_dpt;
      sum_j45 += p.error.delta.j45_dpt;
      ss_j0 += p.error.delta.j0_dpt * p.error.delta.j0_dpt;
      sum_mag += p.measured.cylinder_dpt - p.design.cylinder_dpt;
      sum_u += p.u_j0_dpt;
      ++n;
    }
  const double sd_j0 = std::sqrt(ss_j0 / n), u_j0 = sum_u / n, se = sd_j0 / std::sqrt(n);
  std::printf(
      "noise 0.3 um, %d circles: mean dM %.4f, dJ0 %.4f, dJ45 %.4f D (s.e. %.4f); "
      "scatter of dJ0 %.4f D vs the fits' u %.4f D; mean |C_m| - |C_d| %.4f D\n",
      n, sum_m / n, sum_j0 / n, sum_j45 / n, se, sd_j0, u_j0, sum_mag / n);
  EXPECT_LT(std::abs(sum_m / n), 4 * se);
  EXPECT_LT(std::abs(sum_j0 / n), 4 * se);
  EXPECT_LT(std::abs(sum_j45 / n), 4 * se);
  EXPECT_NEAR(u_j0 / sd_j0, 1.0, 0.35);  // the guard bands come from an honest u
  EXPECT_GT(sum_mag / n, 8 * se);        // |C| of noise alone is positive on average
  ReferencePoints points;
  points.drp_mm = Vec2(0, 0);
  const ReferencePowerResult r = EvaluateReferencePoints(points, lens.Input(), {}, o);
  const Criterion* cyl = Find(r, "DRP.cylinder_error_dpt");
  ASSERT_NE(cyl, nullptr);
  EXPECT_LE(cyl->value, cyl->uncertainty) << Describe(*cyl);
  EXPECT_EQ(cyl->verdict, Verdict::kPass);
  EXPECT_EQ(Find(r, "DRP.axis_error_deg"), nullptr);  // a sphere: no axis tolerance
}

TEST(ReferencePower, TooFewPointsIsIndeterminateWithANote) {
  SampleDesignSpec spec;
  const MadeLens lens = Make(
      spec, [&](double x, double y) { return SampleDesignZ(spec, x, y); }, 0.1, 3,
      2.0);  // a 2 mm raster: ~13 points in a 4 mm disc
  ReferencePoints points;
  points.drp_mm = Vec2(0.3, 0.2);
  const ReferencePowerResult r = EvaluateReferencePoints(points, lens.Input(), {}, {});
  ASSERT_FALSE(r.points[0].fitted);
  const Criterion* c = Find(r, "DRP.mean_sphere_error_dpt");
  ASSERT_NE(c, nullptr);
  EXPECT_EQ(c->verdict, Verdict::kIndeterminate);
  EXPECT_NE(c->note.find("needs at least 20"), std::string::npos) << c->note;
  EXPECT_NEAR(r.points[0].design.mean_sphere_dpt, 530.0 / 88.33, 1e-3);  // still reported
}

// Issue 27.8: a DRP off the design says so in its zones too (not "no tolerance in ..."), and a
// progressive without an NRP says that its addition is not judged.
TEST(ReferencePower, ADrpOffTheDesignAndAMissingNrpSaySo) {
  const SampleDesignSpec spec = Progressive();
  const MadeLens lens = Make(
      spec, [&](double x, double y) { return SampleDesignZ(spec, x, y); }, 0.1, 5, 1.0);
  ReferencePowerOptions o;
  o.lens_type = LensType::kProgressive;
  ReferencePoints points;
  points.drp_mm = Vec2(80, 0);  // beyond the 70 mm blank
  const SiteErrors sites = Sites(lens, 1.0, 27.0, o);
  const ReferencePowerResult r = EvaluateReferencePoints(points, lens.Input(), sites, o);
  for (const char* name : {"DRP.mean_sphere_error_dpt", "DRP.zone_mean_sphere_error_dpt",
                           "DRP.zone_cylinder_error_dpt"}) {
    const Criterion* c = Find(r, name);
    ASSERT_NE(c, nullptr) << name;
    EXPECT_EQ(c->verdict, Verdict::kIndeterminate) << name;
    EXPECT_NE(c->note.find("the design has no surface above this point"), std::string::npos)
        << name << ": " << c->note;
  }
  ASSERT_EQ(r.notes.size(), 1u);
  EXPECT_NE(r.notes[0].find("the addition is not judged"), std::string::npos) << r.notes[0];
  EXPECT_EQ(Find(r, "addition_error_dpt"), nullptr);
  // With both points there is no such note.
  const ReferencePowerResult both = EvaluateReferencePoints(PalPoints(), lens.Input(), {}, o);
  EXPECT_TRUE(both.notes.empty());
}

TEST(ReferencePower, JsonAndFlatPairsCarryEveryField) {
  const SampleDesignSpec spec = Progressive();
  const MadeLens lens = Make(
      spec, [&](double x, double y) { return SampleDesignZ(spec, x, y); }, 0.1, 5);
  ReferencePowerOptions o;
  o.lens_type = LensType::kProgressive;
  o.standard = Standard::kIso21987_2017;
  const ReferencePowerResult r = EvaluateReferencePoints(PalPoints(), lens.Input(), {}, o);
  const nlohmann::json j = ReferencePointsJson(r);
  for (const char* key : {"x_mm", "y_mm", "design_mean_sphere_dpt", "measured_mean_sphere_dpt",
                          "mean_sphere_error_dpt", "design_cylinder_dpt", "measured_cylinder_dpt",
                          "cylinder_error_dpt", "axis_deg", "axis_error_deg", "j0_error_dpt",
                          "j45_error_dpt", "count"})
    EXPECT_TRUE(j["NRP"].contains(key)) << key;
  EXPECT_TRUE(j["addition_error_dpt"].is_number());
  EXPECT_EQ(j["standard"], "iso-21987-2017");
  EXPECT_NEAR(j["NRP"]["y_mm"].get<double>(), -14.0, 0);
  CheckResult checked;  // the flat figures are the figures table's (CheckFigureColumns)
  checked.reference_power = r;
  const auto flat = CheckFigureColumns(checked);
  const auto it = std::find_if(flat.begin(), flat.end(),
                               [](const auto& p) { return p.first == "addition_error_dpt"; });
  ASSERT_NE(it, flat.end());
  EXPECT_NEAR(it->second, 0.0, 0.02);
  EXPECT_EQ(flat.front().first, "DRP.x_mm");
  EXPECT_DOUBLE_EQ(Find(r, "addition_error_dpt")->limit, 0.12);
}

// The report pieces of a made progressive (addition +0.15 D and a 6 um bump in the distance
// zone), written under the test's scratch folder (LENSQC_TEST_KEEP=1 keeps it for a person to
// look at).
TEST(ReferencePower, ReportPiecesOfAMadeProgressive) {
  const SampleDesignSpec spec = Progressive();
  const ReferencePoints points = PalPoints();
  const Vec2 nrp = *points.nrp_mm, bump(2, 11);
  const double c = 0.15 / (1000 * (kIndex - 1));
  auto made = [&](double x, double y) {
    const double r2 = (Vec2(x, y) - nrp).squaredNorm();
    return SampleDesignZ(spec, x, y) - 0.5 * c * r2 * Window(std::sqrt(r2), 8, 14) +
           6e-3 * std::exp(-(Vec2(x, y) - bump).squaredNorm() / 8.0);
  };
  const MadeLens lens = Make(spec, made, 0.05, 3);
  ReferencePowerOptions o;
  o.lens_type = LensType::kProgressive;
  const SiteErrors sites = Sites(lens, 1.0, 27.0, o);
  const ReferencePowerResult r = EvaluateReferencePoints(points, lens.Input(), sites, o);
  const reports::CorridorProfile profile = CorridorProfileOf(r, lens.Input(), -22, 16, 0.5);
  ASSERT_EQ(profile.samples.size(), 77u);
  // The bump's flank lowers the DRP's mean sphere too, so the addition error exceeds 0.15 D.
  EXPECT_NEAR(profile.measured_addition_dpt - profile.design_addition_dpt, r.addition_error_dpt,
              1e-12);
  EXPECT_GT(r.addition_error_dpt, 0.15);
  const reports::ReferenceTable table = ReferenceTableOf(r);
  ASSERT_EQ(table.rows.size(), 4u);
  EXPECT_EQ(table.rows[0].mean_sphere_error_dpt.verdict, Verdict::kPass);
  EXPECT_EQ(table.extra.at(0).second.verdict, Verdict::kFail);  // the addition
  // Issue 33.6: no axis where the measured cylinder is below the axis table's lower bound (ANSI
  // Z80.1: 0.12 D), an axis where it is well above it and its noise.
  size_t without = 0, with = 0;
  for (const reports::ReferenceTableRow& row : table.rows) {
    if (row.measured_cylinder_dpt < 0.12) {
      EXPECT_TRUE(row.no_axis) << row.name << " " << row.measured_cylinder_dpt;
      ++without;
    }
    if (row.measured_cylinder_dpt > 0.2) {
      EXPECT_FALSE(row.no_axis) << row.name << " " << row.measured_cylinder_dpt;
      ++with;
    }
  }
  EXPECT_GT(without, 0u);
  EXPECT_GT(with, 0u);
  const auto marks = ReferenceMapMarks(r);
  ASSERT_EQ(marks.size(), 4u);
  EXPECT_EQ(marks[0].zone_radius_mm, 5.0);
  EXPECT_EQ(marks[3].point_radius_mm, 0.0);  // FC: a cross only
  const auto dir = lensqc::testing::ScratchDir();
  reports::WritePng(reports::RenderCorridorProfile(profile), dir / "pal_corridor.png");
  reports::WritePng(reports::RenderReferenceTable(table), dir / "pal_table.png");
  // The sites' mean-sphere error as a grey map with the marks on it.
  reports::Image map;
  map.width = map.height = 480;
  map.rgb.assign(480 * 480 * 3, 255);
  reports::MapFrame frame;
  frame.px_per_mm = 8;
  frame.centre_px = Vec2(240, 240);
  for (size_t i = 0; i < sites.xy_mm.size(); ++i) {
    const Vec2 p = frame.ToPixel(sites.xy_mm[i]);
    const double v = std::clamp(sites.mean_sphere_error_dpt[i] / 0.5, -1.0, 1.0);
    for (int dy = -4; dy < 4; ++dy)
      for (int dx = -4; dx < 4; ++dx) {
        const int x = static_cast<int>(p.x()) + dx, y = static_cast<int>(p.y()) + dy;
        if (x < 0 || y < 0 || x >= 480 || y >= 480) continue;
        uint8_t* px = &map.rgb[(static_cast<size_t>(y) * 480 + x) * 3];
        px[0] = static_cast<uint8_t>(v > 0 ? 255 : 255 * (1 + v));
        px[1] = static_cast<uint8_t>(255 * (1 - std::abs(v)));
        px[2] = static_cast<uint8_t>(v < 0 ? 255 : 255 * (1 - v));
      }
  }
  reports::MarkReferencePoints(reports::View(map), frame, marks);
  reports::WritePng(map, dir / "pal_marks.png");
}

// A zone's maxima skip sites without a value, and take the sites' own (noise-debiased) cylinder
// error when they give one, else 2 |(dJ0, dJ45)|.
TEST(ReferencePower, ZoneMaximaSkipMissingSitesAndTakeTheSitesCylinder) {
  SiteErrors s;
  s.xy_mm = {Vec2(0, 0), Vec2(1, 0), Vec2(9, 0)};
  s.mean_sphere_error_dpt = {0.02, std::nan(""), 0.5};
  s.j0_error_dpt = {0.03, 0.0, 0.0};
  s.j45_error_dpt = {0.04, 0.0, 0.0};
  ZoneErrors z = EvaluateZone("DRP", Vec2(0, 0), 5, s);
  EXPECT_EQ(z.count, 1u);  // the NaN site skipped, the far one outside
  EXPECT_DOUBLE_EQ(z.max_abs_mean_sphere_error_dpt, 0.02);
  EXPECT_DOUBLE_EQ(z.max_cylinder_error_dpt, 0.1);
  s.cylinder_error_dpt = {0.07, 0.0, 0.0};
  z = EvaluateZone("DRP", Vec2(0, 0), 5, s);
  EXPECT_DOUBLE_EQ(z.max_cylinder_error_dpt, 0.07);
  s.j0_error_dpt.pop_back();
  EXPECT_THROW(EvaluateZone("DRP", Vec2(0, 0), 5, s), InvalidInputError);
}

class ReferencePointsFile : public ::testing::Test {
 protected:
  std::filesystem::path Write(const std::string& text) {
    const auto dir = lensqc::testing::ScratchRoot() / "reference-points";
    std::filesystem::create_directories(dir);
    const auto path = dir / ("points_" + std::to_string(counter_++) + ".json");
    std::ofstream(path) << text;
    return path;
  }
  std::string ErrorOf(const std::string& text) {
    const auto path = Write(text);
    try {
      ReadReferencePoints(path);
    } catch (const InvalidInputError& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find(path.string()), std::string::npos) << m;  // names the file
      EXPECT_EQ(m.find('\n'), std::string::npos) << m;           // one line
      return m;
    }
    ADD_FAILURE() << "accepted: " << text;
    return "";
  }
  int counter_ = 0;
};

TEST_F(ReferencePointsFile, ReadsAnySubset) {
  const ReferencePoints p = ReadReferencePoints(Write(R"({"DRP": [0, 8], "NRP": [-2.5, -14]})"));
  ASSERT_TRUE(p.drp_mm && p.nrp_mm);
  EXPECT_FALSE(p.prp_mm || p.fc_mm);
  EXPECT_EQ(*p.nrp_mm, Vec2(-2.5, -14));
  const ReferencePoints all = ReadReferencePoints(
      Write(R"({"FC": [0, 4], "PRP": [0, 0], "NRP": [1, -14], "DRP": [0, 8]})"));
  EXPECT_EQ(all.Named().size(), 4u);
  EXPECT_EQ(all.Named()[0].first, "DRP");
}

TEST_F(ReferencePointsFile, RejectsWithOneLineNamingFileAndKey) {
  EXPECT_NE(ErrorOf(R"({"DRP": [0, 8], "XRP": [1, 2]})").find("'XRP'"), std::string::npos);
  EXPECT_NE(ErrorOf(R"({"DRP": [0, 8], "DRP": [0, 9]})").find("'DRP' appears twice"),
            std::string::npos);
  EXPECT_NE(ErrorOf(R"({"NRP": [0, 8, 1]})").find("NRP must be [x, y]"), std::string::npos);
  EXPECT_NE(ErrorOf(R"({"NRP": [0, "8"]})").find("NRP must be [x, y]"), std::string::npos);
  EXPECT_NE(ErrorOf(R"({"NRP": {"x": 0, "y": 8}})").find("NRP"), std::string::npos);
  EXPECT_NE(ErrorOf(R"({"PRP": [1e999, 0]})").find(""), std::string::npos);  // beyond double
  EXPECT_NE(ErrorOf(R"([[0, 8]])").find("one JSON object"), std::string::npos);
  EXPECT_NE(ErrorOf(R"({})").find("names no reference point"), std::string::npos);
  EXPECT_NE(ErrorOf(R"({"DRP": [0, 8],})").find("not valid JSON"), std::string::npos);
  EXPECT_THROW(ReadReferencePoints("/nonexistent/points.json"), IoError);
}

TEST(ReferencePowerOptions, ValidateNamesTheOption) {
  ReferencePowerOptions o;
  o.point_radius_mm = 0;
  EXPECT_THROW(o.Validate(), InvalidInputError);
  o = {};
  o.zone_radius_mm = std::nan("");
  try {
    o.Validate();
    FAIL();
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("--zone-radius-mm"), std::string::npos);
  }
}

}  // namespace
}  // namespace lensqc::qc
