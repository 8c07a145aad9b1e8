// Fuzzes the batch manifest reader (CSV header naming columns, quoted fields, lens ids that must
// be safe as folder names).
#include "fuzz_input.h"
#include "qc/plant/batch.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace lensqc;
  const auto path = fuzz::WriteInput(data, size, ".csv");
  fuzz::ExpectCleanOutcome([&] { qc::ReadManifest(path); });
  return 0;
}
