// The form objects of result.json and the batch's flat columns.
#include "qc/check/form_json.h"
#include "qc/check/figures.h"

#include <gtest/gtest.h>

#include <cmath>

namespace lensqc::qc {
namespace {

ZernikeFit AstigmaticFit() {
  std::vector<Vec2> p;
  std::vector<double> d;
  for (int i = -30; i <= 30; ++i)
    for (int j = -30; j <= 30; ++j)
      if (std::hypot(i, j) <= 30) {
        p.emplace_back(i, j);
        d.push_back(2.0 * (i * i - j * j) / 900.0);
      }
  return FitZernike(p, d, {.order = 8, .radius_mm = 30});
}

TEST(FormJson, ZernikeObjectHasTheIssuesKeys) {
  const ZernikeFit fit = AstigmaticFit();
  const nlohmann::json j = ZernikeJson(fit);
  std::vector<std::string> keys;
  for (const auto& [k, v] : j.items()) keys.push_back(k);
  EXPECT_EQ(keys, (std::vector<std::string>{"coefficients_um", "normalisation", "order", "ordering",
                                            "radius_mm", "residual_rms_um", "terms"}));
  EXPECT_EQ(j["ordering"], "ANSI Z80.28 / OSA single index j");
  EXPECT_EQ(j["normalisation"], "orthonormal on the unit disk");
  EXPECT_EQ(j["order"], 8);
  EXPECT_EQ(j["radius_mm"], 30.0);
  ASSERT_EQ(j["coefficients_um"].size(), 45u);
  EXPECT_NEAR(j["coefficients_um"][5].get<double>(), 2.0 / std::sqrt(6), 1e-12);
  ASSERT_EQ(j["terms"].size(), 17u);  // j 0..14, 24, 40
  EXPECT_EQ(j["terms"][5]["name"], "astigmatism 0°/90° (vertical)");
  EXPECT_EQ(j["terms"][5]["key"], "astigmatism_vertical");
  EXPECT_EQ(j["terms"][5]["n"], 2);
  EXPECT_EQ(j["terms"][5]["m"], 2);
  EXPECT_EQ(j["terms"][12]["key"], "spherical");
  EXPECT_EQ(j["terms"][16]["j"], 40);
}

TEST(FormJson, Iso10110ObjectInMicrometresAndNanometres) {
  Iso10110Figures f;
  f.radius_mm = 30;
  f.sagitta_error_um = -1.5;
  f.irregularity_pv_um = 0.4;
  f.rotational_irregularity_pv_um = 0.1;
  f.rms_total_um = 0.5;
  f.rms_irregularity_um = 0.08;
  f.rms_asymmetric_um = 0.06;
  const nlohmann::json j = Iso10110Json(f);
  EXPECT_EQ(j["sagitta_error_um"], -1.5);
  EXPECT_EQ(j["sagitta_error_nm"], -1500.0);
  EXPECT_NEAR(j["rms_a_nm"].get<double>(), 60.0, 1e-9);
  EXPECT_NEAR(j["rotationally_symmetric_irregularity_nm"].get<double>(), 100.0, 1e-9);
  EXPECT_EQ(j["notation"], "3/1.500(0.400/0.100) RMSt<0.500; RMSi<0.080; RMSa<0.060");
  EXPECT_EQ(j["notation_unit"], "um, each figure rounded up to 0.001 um");
}

// The form language's lens-level figures (the figures table's rows, CheckFigureColumns).
TEST(FormJson, FlatColumnsHaveFixedNames) {
  CheckResult r;
  r.form_language.zernike = AstigmaticFit();
  r.form_language.iso10110 = Iso10110Figures{};
  const auto cols = CheckFigureColumns(r);
  std::vector<std::string> names;
  for (const auto& c : cols) names.push_back(c.first);
  ASSERT_EQ(names.size(), 17u + 2u + 6u);
  EXPECT_EQ(names[0], "zernike_piston_um");
  EXPECT_EQ(names[4], "zernike_defocus_um");
  EXPECT_EQ(names[16], "zernike_tertiary_spherical_um");
  EXPECT_EQ(names[17], "zernike_residual_rms_um");
  EXPECT_EQ(names.back(), "iso10110_rmsa_um");
  EXPECT_NEAR(cols[5].second, 2.0 / std::sqrt(6), 1e-12);
}

}  // namespace
}  // namespace lensqc::qc
