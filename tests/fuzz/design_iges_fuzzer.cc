// Fuzzes design loading from IGES bytes through OpenCASCADE.
#include "design_fuzzer.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  lensqc::fuzz::ReadDesignBytes(data, size, ".igs");
  return 0;
}
