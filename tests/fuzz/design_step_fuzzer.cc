// Fuzzes design loading from STEP bytes through OpenCASCADE.
#include "design_fuzzer.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  lensqc::fuzz::ReadDesignBytes(data, size, ".step");
  return 0;
}
