// Fuzzes the PLY readers: the point-set reader (ASCII and binary, both byte orders, any vertex
// properties) and the Stanford range-grid reader used by `lensqc register`.
#include "metrology/range_grid_ply.h"
#include "point_set_fuzzer.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace lensqc;
  fuzz::ReadPointSetBytes(data, size, ".ply");
  const auto path = fuzz::WriteInput(data, size, ".ply");
  fuzz::ExpectCleanOutcome([&] {
    if (!metrology::IsRangeGridPly(path)) return;
    metrology::RangeGridReport report;
    metrology::ReadRangeGridPly(path, {}, &report);
  });
  return 0;
}
