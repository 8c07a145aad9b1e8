// Reading measured point sets (probe ball centres or scanner points) from whitespace XYZ, CSV and
// PLY files, with the checks a measurement file deserves: every bad field is an error naming its
// line, and suspicious content (duplicates, far-away points, a unit mix-up) is reported, never
// silently dropped.
#pragma once

#include <array>
#include <functional>
#include <string_view>
#include <cstddef>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/point_set.h"

namespace lensqc::metrology {

enum class PointFormat {
  kAuto,  // by extension: .xyz .txt .asc -> kXyz, .csv -> kCsv, .ply -> kPly
  kXyz,   // whitespace-separated columns, '#' comment lines
  kCsv,   // header line with column names; ',' or ';' separated
  kPly,   // vertices of a PLY file (ascii, binary little or big endian)
};

enum class LengthUnit { kMicrometre, kMillimetre, kMetre };

// "um" (or "µm"), "mm", "m"; throws InvalidInputError otherwise.
LengthUnit ParseLengthUnit(const std::string& text);
// "um", "mm" or "m": the name ParseLengthUnit reads back.
const char* UnitName(LengthUnit unit);
// Millimetres per unit: 1e-3, 1, 1e3.
double MillimetresPer(LengthUnit unit);
std::string ToString(PointFormat format);

struct PointSetReadOptions {
  PointFormat format = PointFormat::kAuto;     // kAuto picks by extension
  LengthUnit unit = LengthUnit::kMillimetre;   // unit of the file's coordinates; scaled to mm
  std::array<int, 3> xyz_columns = {0, 1, 2};  // 0-based columns of x, y, z in XYZ files
  std::array<std::string, 3> csv_columns = {"x", "y", "z"};  // CSV header names (any case)
  size_t min_points = 3;                 // fewer points than this is an error (>= 3)
  // Points closer than this are duplicates (>= 0). 1 nm: far below any probe's resolution
  // (0.1 um) and far above the round-off of coordinates of ~100 mm (1e-14 mm).
  double duplicate_tolerance_mm = 1e-6;
  // More points than this within duplicate_tolerance_mm of one point is an error (>= 2): a stuck
  // probe or a file written in a loop, not a measurement (each point measured twice is read, and
  // a cluster of copies would make every neighbour search around it visit them all).
  size_t max_points_per_position = 1000;
  int far_neighbour_k = 6;               // far-point rule uses the k-th nearest neighbour (>= 1)
  double far_factor = 8.0;               // ... flagged beyond this times its median (> 1)
  bool check_units = true;               // warn when the extent suggests a unit mix-up
  // XYZ files are read in windows of this many bytes (whole lines; >= 1), one buffer reused, so
  // that a scanner's file is never held as text beside its points; CSV and PLY are read whole.
  size_t window_bytes = size_t{64} << 20;
  // Given every byte of the file, in order, as it is read (a hash of exactly what was parsed,
  // without a second reading of the file).
  std::function<void(std::string_view bytes)> on_bytes;
  void Validate() const;                 // throws InvalidInputError naming the field
};

// What the reader saw. Points are never dropped: duplicates and far points are listed here so the
// caller decides (registration's robust kernel, or a message to the operator).
struct PointSetReport {
  PointFormat format = PointFormat::kAuto;  // the format actually read
  size_t num_points = 0;
  long lines_read = 0;           // text lines (or PLY vertex records) looked at
  long lines_skipped = 0;        // comment and blank lines
  double extent_mm = 0;          // largest side of the bounding box, after unit scaling
  bool unit_suspect = false;     // extent_mm > 1000 or < 1: a lens is 20-120 mm across
  double median_spacing_mm = 0;  // median nearest-neighbour distance (duplicates excluded)
  // Points that repeat an earlier point within duplicate_tolerance_mm: their index, their source
  // line and the source line of the earlier point they repeat.
  std::vector<size_t> duplicate_indices;
  std::vector<long> duplicate_lines;
  std::vector<long> duplicate_of_lines;
  // Points whose k-th nearest neighbour is farther than far_factor times the median of that
  // distance over the set (k = far_neighbour_k): stray points away from the measured surface.
  double far_threshold_mm = 0;
  std::vector<size_t> far_indices;
  std::vector<long> far_lines;
  // Each point's nearest points, itself (or an earlier copy) first, ties by index: rows of
  // `nearest_row` (NeighborIndex::Nearest, at least 9 = itself and 8), found for the far-point
  // rule and kept for what looks at the same neighbourhoods later (a check's local outliers).
  std::shared_ptr<const std::vector<uint32_t>> nearest;
  size_t nearest_row = 0;
  std::vector<std::string> warnings;  // each also logged with LogWarning
  double seconds = 0;
};

// Reads a point set; coordinates in mm in the file's (measurement) frame. Fills source_lines
// (text line, or 1-based vertex record for binary PLY) and, for PLY with nx, ny, nz, normals.
// Throws IoError if the path is missing, a directory, or unreadable; InvalidInputError
// "path:line: message" for bad content (non-numeric field, wrong column count, NaN or infinite
// value, missing CSV column, malformed PLY, fewer than min_points points).
PointSet ReadPointSet(const std::filesystem::path& path,
                      const PointSetReadOptions& options = {},
                      PointSetReport* report = nullptr);

// The duplicate, far-point, spacing and unit checks that ReadPointSet runs, for point sets from
// elsewhere. Fills the corresponding fields of `report` (and logs its warnings). Duplicates are
// found in time linear in the points (a hash grid), however many copies of one position there
// are. Throws InvalidInputError "SOURCE:LINE: ..." when more than max_points_per_position points
// lie at one position.
void CheckPointSet(const PointSet& points,
                   const PointSetReadOptions& options,
                   PointSetReport* report);

// A lens measurement covers an area: throws InvalidInputError naming `path` when fewer than
// `min_distinct` points are distinct (`duplicates` from PointSetReport), when all points are at one
// position, or when they lie along one line (RMS spread across below 1 % of that along: a single
// scan line, a stuck axis).
void RequireAreaCoverage(const std::filesystem::path& path, const std::vector<Vec3>& points,
                         size_t duplicates, size_t min_distinct);

// Writes "x y z" lines (mm) with a '#' comment header; atomic (temporary file, then rename).
// 12 significant digits keep 0.1 nm on 100 mm coordinates, far below any probe's resolution;
// 17 is lossless. Throws IoError, or InvalidInputError for digits outside 6..17.
void WriteXyz(const PointSet& points,
              const std::filesystem::path& path,
              const std::string& comment = "",
              int significant_digits = 12);

}  // namespace lensqc::metrology
