// Shared by the XYZ, CSV and PLY harnesses: read the bytes as a point set of the format the
// extension names.
#pragma once
#include "fuzz_input.h"
#include "metrology/point_set_io.h"

namespace lensqc::fuzz {

inline void ReadPointSetBytes(const uint8_t* data, size_t size, const std::string& ext) {
  const auto path = WriteInput(data, size, ext);
  ExpectCleanOutcome([&] {
    metrology::PointSetReport report;
    metrology::ReadPointSet(path, {}, &report);
  });
}

}  // namespace lensqc::fuzz
