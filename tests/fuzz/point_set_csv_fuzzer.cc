// Fuzzes the CSV point-set reader (header with column names in any order, ',' or ';').
#include "point_set_fuzzer.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  lensqc::fuzz::ReadPointSetBytes(data, size, ".csv");
  return 0;
}
