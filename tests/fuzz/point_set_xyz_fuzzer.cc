// Fuzzes the whitespace XYZ point-set reader (comments, extra columns, numbers of any form).
#include "point_set_fuzzer.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  lensqc::fuzz::ReadPointSetBytes(data, size, ".xyz");
  return 0;
}
