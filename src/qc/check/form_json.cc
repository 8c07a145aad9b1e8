#include "qc/check/form_json.h"

namespace lensqc::qc {

nlohmann::json ZernikeJson(const ZernikeFit& fit) {
  nlohmann::json terms = nlohmann::json::array();
  for (int j = 0; j < static_cast<int>(fit.coefficients.size()); ++j) {
    if (!ZernikeIsNamed(j)) continue;
    const ZernikeIndex z = ZernikeNm(j);
    terms.push_back({{"j", j},
                     {"n", z.n},
                     {"m", z.m},
                     {"name", ZernikeName(j)},
                     {"key", ZernikeKey(j)},
                     {"coefficient_um", fit.coefficients[static_cast<size_t>(j)]}});
  }
  return {{"ordering", fit.ordering},
          {"normalisation", fit.normalisation},
          {"radius_mm", fit.radius_mm},
          {"order", fit.order},
          {"coefficients_um", fit.coefficients},
          {"residual_rms_um", fit.residual_rms},
          {"terms", terms}};
}

nlohmann::json Iso10110Json(const Iso10110Figures& f) {
  nlohmann::json j;
  j["radius_mm"] = f.radius_mm;
  const auto both = [&](const char* name, double um) {
    j[std::string(name) + "_um"] = um;
    j[std::string(name) + "_nm"] = um * 1e3;
  };
  both("sagitta_error", f.sagitta_error_um);
  both("irregularity", f.irregularity_pv_um);
  both("rotationally_symmetric_irregularity", f.rotational_irregularity_pv_um);
  both("rms_t", f.rms_total_um);
  both("rms_i", f.rms_irregularity_um);
  both("rms_a", f.rms_asymmetric_um);
  j["notation"] = f.Notation();
  j["notation_unit"] = "um, each figure rounded up to 0.001 um";
  return j;
}

}  // namespace lensqc::qc
