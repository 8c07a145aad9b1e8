// The per-point output of a check (issue 31): deviations.csv and deviations.ply, the same columns.
#pragma once

#include <filesystem>

#include "qc/check/check.h"

namespace lensqc::qc {

// Writes deviations.csv: a header line and one row per measured point (every column). Throws
// IoError naming `path`.
void WriteDeviationsCsv(const CheckResult& result, const std::filesystem::path& path);

// Writes deviations.ply: binary little-endian PLY, one vertex per measured point with x y z (the
// measured point, mm, measurement frame; what a viewer shows) and the CSV's other columns as
// properties under the CSV's names: index (uint32), source_line (int32, 0 where none),
// x/y/z_design_mm and deviation_um (float64), outlier and in_aperture (uint8), the power columns
// (float32; NaN where not determined). Throws IoError naming `path`.
void WriteDeviationsPly(const CheckResult& result, const std::filesystem::path& path);

}  // namespace lensqc::qc
