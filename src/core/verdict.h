// A lens's (or a criterion's) verdict: what the check judges (qc) and what the reports draw and
// colour (reports), one type for both.
#pragma once

#include <string>

namespace lensqc {

enum class Verdict { kPass, kFail, kIndeterminate, kError };
// "pass", "fail", "indeterminate", "error".
const char* ToString(Verdict v);
// ToString's inverse; any other text is kError.
Verdict VerdictFromString(const std::string& text);

}  // namespace lensqc
