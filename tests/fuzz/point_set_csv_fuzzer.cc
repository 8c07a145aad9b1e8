// Fuzzes the CSV point-set reader (header with column names in any order, ',' or ';').
#include "fuzz_input.h"
#include "metrology/point_set_io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace lensqc;
  const auto path = fuzz::WriteInput(data, size, ".csv");
  fuzz::ExpectCleanOutcome([&] {
    metrology::PointSetReport report;
    metrology::ReadPointSet(path, {}, &report);
  });
  return 0;
}
