#include "core/verdict.h"

namespace lensqc {

const char* ToString(Verdict v) {
  switch (v) {
    case Verdict::kPass: return "pass";
    case Verdict::kFail: return "fail";
    case Verdict::kIndeterminate: return "indeterminate";
    case Verdict::kError: return "error";
  }
  return "error";
}

Verdict VerdictFromString(const std::string& text) {
  for (Verdict v : {Verdict::kPass, Verdict::kFail, Verdict::kIndeterminate, Verdict::kError})
    if (text == ToString(v)) return v;
  return Verdict::kError;
}

}  // namespace lensqc
