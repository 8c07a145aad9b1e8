// Fuzzes the tolerance file reader (JSON: limits, uncertainties).
#include "fuzz_input.h"
#include "qc/check/check.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace lensqc;
  const auto path = fuzz::WriteInput(data, size, ".json");
  fuzz::ExpectCleanOutcome([&] { qc::ReadToleranceFile(path, qc::Tolerances{}); });
  return 0;
}
