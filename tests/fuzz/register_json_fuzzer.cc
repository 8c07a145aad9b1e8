// Fuzzes the JSON files of `lensqc register`: the start pose (--init FILE) and the views
// (--views FILE).
#include "cli/pose_files.h"
#include "fuzz_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace lensqc;
  const auto path = fuzz::WriteInput(data, size, ".json");
  fuzz::ExpectCleanOutcome([&] { cli::ReadInitPose(path); });
  fuzz::ExpectCleanOutcome([&] { cli::ReadViews(path); });
  return 0;
}
