// Settings a point file declares about its measurement in its leading comments, so that a
// measuring machine's program (or lensqc make-sample) can carry them with the points:
//   XYZ, CSV:  # aperture_mm=60 probe_radius_mm=1 refractive_index=1.53
//   PLY:       comment aperture_mm=60
// Only these keys are taken; any other word in a comment is ignored. An option given on the
// command line or in a manifest always wins over the file (the check logs which was used).
#pragma once

#include <filesystem>
#include <optional>
#include <string>

namespace lensqc::metrology {

struct PointFileSettings {
  std::optional<double> aperture_mm;       // clear aperture diameter the file was measured over
  std::optional<double> probe_radius_mm;   // probe ball radius of the measurement
  std::optional<double> refractive_index;  // of the lens material
};

// Reads the comments before the first data line (at most the first 1000 lines). Throws IoError if
// the file cannot be read; InvalidInputError "path:line: ..." for a known key whose value is not
// a plain decimal number in its range (aperture and radius > 0 and < 1000 mm, index in (1, 3)),
// or a key given twice.
PointFileSettings ReadPointFileSettings(const std::filesystem::path& path);

// The probe radius and refractive index a run uses, by the one rule of every command: a value
// given as an option (not NaN; NaN is "auto") wins, then what the point file declares, then the
// default (0 mm: surface points; kDefaultIndex). The sources in words, for the log and
// result.json: "the option", "<file_name>'s probe_radius_mm comment" or "the default".
struct PointFileValues {
  double probe_radius_mm = 0;
  double refractive_index = 0;
  std::string probe_radius_source;
  std::string refractive_index_source;
};
PointFileValues ResolvePointFileValues(double given_probe_radius_mm,
                                       double given_refractive_index,
                                       const PointFileSettings& settings,
                                       const std::string& file_name);

}  // namespace lensqc::metrology
