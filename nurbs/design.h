// Reading and writing lens designs (STEP, IGES) with OpenCASCADE, hidden behind lensqc types.
//
// A file may hold one bare B-spline surface or the faces of a whole lens (front, back, edge). The
// optical surface is chosen by one stated rule (see kSelectionRule) unless the caller names a face.
// Every length is in millimetres whatever unit the file declares.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/geometry.h"

namespace lensqc::nurbs {

// The rule ReadDesign uses when DesignReadOptions::face is not set: the front surface seen from +z.
inline constexpr const char* kSelectionRule =
    "largest area projected on the xy plane; among faces within 1 % of it, the highest centroid z";

struct DesignReadOptions {
  // 0-based index of the face to use instead of the selection rule; unset: the rule.
  std::optional<int> face;
  // A folder where the shape a STEP or IGES file translates to is kept as an OpenCASCADE binary
  // BRep, keyed by `sha256`, and read back instead of translating the file again (a station's
  // next process reading the same design: the translation is most of a small lens's start-up).
  // Empty, or `sha256` empty: no cache. A cache file that cannot be read is ignored (translated
  // again and rewritten); one that cannot be written is left out, at debug level.
  std::filesystem::path cache_dir;
  std::string sha256;  // the file's SHA-256 (hex) as the caller hashed it; the cache's key

  // Throws InvalidInputError naming the field if a value is out of range.
  void Validate() const;
};

// One face of the file, as listed for the user.
struct FaceInfo {
  int index = 0;                     // 0-based, in the file's face order
  std::string surface_type;          // "BSplineSurface", "SphericalSurface", ...
  double area_mm2 = 0;               // true area of the trimmed face
  double projected_area_xy_mm2 = 0;  // area of its shadow on the xy plane
  Vec3 centroid = Vec3::Zero();      // area centroid, mm
  Aabb bounds;                       // mm
};

struct Design {
  std::shared_ptr<const ExactSurface> surface;  // the chosen face, lengths in mm
  int face_index = 0;                           // which entry of `faces` it is
  std::vector<FaceInfo> faces;                  // every face of the file
  std::string selection_rule;                   // one line: why face_index was chosen
  std::string format;                           // "STEP" or "IGES"
  std::string declared_unit;                    // length unit as the file names it ("MM", "inch")
  std::filesystem::path path;                   // the file read
};

// Reads a STEP (.step, .stp) or IGES (.iges, .igs) file; the extension is case-insensitive.
// Throws IoError if the file is missing, a folder or unreadable; InvalidInputError (naming the
// file and, where OpenCASCADE reports them, the failing entity numbers) if it cannot be parsed,
// holds no face, fails to transfer, has an unknown extension, or options.face is out of range.
Design ReadDesign(const std::filesystem::path& path, const DesignReadOptions& options = {});

// Removes the design cache's files for this key (options.cache_dir, options.sha256), if any: for
// a caller that finds the file changed while it was read, so that the key never names a shape
// of other bytes.
void ForgetCachedDesign(const DesignReadOptions& options);

// Writes the surface as one face to STEP or IGES, chosen by the extension, atomically (a
// temporary in the same folder, then a rename). An untrimmed face goes out as a bare B-spline face
// (another surface type is converted: same geometry, new parametrisation); a trimmed face as it is,
// trim included. STEP keeps about 12 significant digits, IGES about 9 decimals. Throws
// InvalidInputError if `surface` was not made by this module (ReadDesign or MakeSampleDesign) or
// the extension is unknown; IoError if the file cannot be written.
void WriteDesign(const ExactSurface& surface, const std::filesystem::path& path);

}  // namespace lensqc::nurbs
