#include "qc/check/deviations_file.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <ostream>
#include <string>
#include <vector>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/parallel.h"
#include "core/text.h"
#include "reports/csv.h"

namespace lensqc::qc {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// A column of the per-point output: its CSV header name (the PLY property's, but x y z for the
// measured point) and the PLY type it is stored as.
enum class Store { kUint32, kInt32, kUint8, kFloat32, kFloat64 };
struct Column {
  const char* csv_name;
  const char* ply_name;
  Store store;
};
constexpr std::array<Column, 19> kColumns = {{
    {"index", "index", Store::kUint32},
    {"source_line", "source_line", Store::kInt32},
    {"x_measured_mm", "x", Store::kFloat64},
    {"y_measured_mm", "y", Store::kFloat64},
    {"z_measured_mm", "z", Store::kFloat64},
    {"x_design_mm", "x_design_mm", Store::kFloat64},
    {"y_design_mm", "y_design_mm", Store::kFloat64},
    {"z_design_mm", "z_design_mm", Store::kFloat64},
    {"deviation_um", "deviation_um", Store::kFloat64},
    {"outlier", "outlier", Store::kUint8},
    {"in_aperture", "in_aperture", Store::kUint8},
    {"design_mean_sphere_dpt", "design_mean_sphere_dpt", Store::kFloat32},
    {"measured_mean_sphere_dpt", "measured_mean_sphere_dpt", Store::kFloat32},
    {"design_cylinder_dpt", "design_cylinder_dpt", Store::kFloat32},
    {"measured_cylinder_dpt", "measured_cylinder_dpt", Store::kFloat32},
    {"mean_sphere_deviation_dpt", "mean_sphere_deviation_dpt", Store::kFloat32},
    {"cylinder_deviation_dpt", "cylinder_deviation_dpt", Store::kFloat32},
    {"design_fitted_mean_sphere_dpt", "design_fitted_mean_sphere_dpt", Store::kFloat32},
    {"design_fitted_cylinder_dpt", "design_fitted_cylinder_dpt", Store::kFloat32},
}};

using Row = std::array<double, kColumns.size()>;

// Point i's values in kColumns' order (NaN where unknown).
Row RowOf(const CheckResult& r, size_t i) {
  const Vec3& c = r.centres_measurement[i];
  const Vec3& p = r.field.surface_design[i];
  const metrology::PowerField& w = r.power;
  return {static_cast<double>(i),
          i < r.source_lines.size() ? static_cast<double>(r.source_lines[i]) : kNaN,
          c.x(), c.y(), c.z(), p.x(), p.y(), p.z(), r.field.deviation_um[i],
          static_cast<double>(r.field.is_outlier[i]), static_cast<double>(r.field.in_aperture[i]),
          w.design_mean_sphere_dpt[i], w.measured_mean_sphere_dpt[i], w.design_cylinder_dpt[i],
          w.measured_cylinder_dpt[i], w.mean_sphere_deviation_dpt[i], w.cylinder_deviation_dpt[i],
          w.design_fitted_mean_sphere_dpt[i], w.design_fitted_cylinder_dpt[i]};
}

size_t StoreBytes(Store s) {
  switch (s) {
    case Store::kUint8: return 1;
    case Store::kUint32:
    case Store::kInt32:
    case Store::kFloat32: return 4;
    case Store::kFloat64: return 8;
  }
  return 8;
}

const char* PlyTypeName(Store s) {
  switch (s) {
    case Store::kUint8: return "uchar";
    case Store::kUint32: return "uint";
    case Store::kInt32: return "int";
    case Store::kFloat32: return "float";
    case Store::kFloat64: return "double";
  }
  return "double";
}

// Appends `v` as `s`, little-endian (the format's byte order; this build's too, checked below).
template <typename T>
char* Put(char* at, T v) {
  std::memcpy(at, &v, sizeof v);
  return at + sizeof v;
}
char* PutValue(char* at, Store s, double v) {
  switch (s) {
    case Store::kUint8: return Put(at, static_cast<uint8_t>(v != 0));
    case Store::kUint32: return Put(at, static_cast<uint32_t>(v));
    case Store::kInt32: return Put(at, static_cast<int32_t>(std::isfinite(v) ? v : 0));
    case Store::kFloat32: return Put(at, static_cast<float>(v));
    case Store::kFloat64: return Put(at, v);
  }
  return at;
}

}  // namespace

void WriteDeviationsCsv(const CheckResult& r, const std::filesystem::path& path) {
  std::vector<std::string> columns;
  for (const Column& c : kColumns) columns.emplace_back(c.csv_name);
  reports::WriteCsvRows(columns, r.centres_measurement.size(),
                        [&](size_t i, double* values) {
                          const Row row = RowOf(r, i);
                          std::copy(row.begin(), row.end(), values);
                        },
                        path, reports::CsvTable().significant_digits);
}

void WriteDeviationsPly(const CheckResult& r, const std::filesystem::path& path) {
  static_assert(std::endian::native == std::endian::little,
                "deviations.ply is written as binary_little_endian from memory");
  const size_t n = r.centres_measurement.size();
  size_t record = 0;
  std::string header = "ply\nformat binary_little_endian 1.0\n";
  header += "comment lensqc deviations: x y z the measured points (mm, measurement frame), the "
            "columns of deviations.csv as properties\n";
  header += Str("element vertex ", n, "\n");
  for (const Column& c : kColumns) {
    header += Str("property ", PlyTypeName(c.store), " ", c.ply_name, "\n");
    record += StoreBytes(c.store);
  }
  header += "end_header\n";
  WriteFileAtomically(path, [&](std::ostream& out) {
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    // Records filled in blocks on all cores, written in order; a block at a time bounds the
    // bytes held (a million points are 98 MB).
    constexpr size_t kBlockPoints = 65536;
    std::vector<char> block;
    for (size_t first = 0; first < n; first += kBlockPoints) {
      const size_t count = std::min(kBlockPoints, n - first);
      block.resize(count * record);
      ParallelFor(count, [&](size_t begin, size_t end) {
        for (size_t k = begin; k < end; ++k) {
          const Row row = RowOf(r, first + k);
          char* at = block.data() + k * record;
          for (size_t c = 0; c < kColumns.size(); ++c) at = PutValue(at, kColumns[c].store, row[c]);
        }
      });
      out.write(block.data(), static_cast<std::streamsize>(block.size()));
    }
  });
}

}  // namespace lensqc::qc
