// The form language in result.json and in the batch's flat outputs: `form.zernike` and
// `form.iso10110_5` objects, and (name, value) columns for summary.csv / summary.json / history.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "core/iso10110_5.h"
#include "core/zernike.h"

namespace lensqc::qc {

// {"ordering", "normalisation", "radius_mm", "order", "coefficients_um": [c_0 .. c_J-1],
//  "residual_rms_um", "terms": [{"j", "n", "m", "name", "key", "coefficient_um"}, ...]}
// with "terms" listing the fitted terms that have a common name (j 0..14, 24, 40).
nlohmann::json ZernikeJson(const ZernikeFit& fit_um);

// {"radius_mm", "sagitta_error_um", "sagitta_error_nm", "irregularity_um", "irregularity_nm",
//  "rotationally_symmetric_irregularity_um"/"_nm", "rms_t_um"/"_nm", "rms_i_um"/"_nm",
//  "rms_a_um"/"_nm", "notation", "notation_unit"}.
nlohmann::json Iso10110Json(const Iso10110Figures& figures);

}  // namespace lensqc::qc
