// Fuzzes the JSON files of `lensqc register`: the start pose (--init FILE) and the views
// (--views FILE).
#include "qc/check/register_scans.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace lensqc;
  const auto path = fuzz::WriteInput(data, size, ".json");
  fuzz::ExpectCleanOutcome([&] { qc::ReadInitPose(path); });
  fuzz::ExpectCleanOutcome([&] { qc::ReadViews(path); });
  return 0;
}
