// The pipeline behind `lensqc register`: reads two surfaces (meshes, Stanford range-grid PLY or
// point clouds), opens a GL context, optionally guesses the start pose, registers by the depth
// buffer, and writes the result JSON and the aligned mesh.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/rigid3.h"
#include "metrology/range_grid_ply.h"
#include "registration/scan_registration.h"

namespace lensqc::qc {

struct RegisterScansOptions {
  std::filesystem::path fixed_path;   // the fixed surface
  std::filesystem::path moving_path;  // the moving surface
  metrology::RangeGridOptions grid;   // how range-grid PLY files are triangulated
  registration::ScanRegistrationOptions registration;  // levels, viewport, views
  bool automatic_initial_guess = false;  // search the start pose (GuessScanPose)
  Rigid3d initial_fixed_from_moving;     // the start pose when not searched (identity by default)
  std::string init_description = "identity";  // how the start pose was given, for the JSON
  std::string views_description = "auto";     // how the views were given, for the JSON
  // A result is implausible (reported, exit 1) when less of MOVING than this lies on FIXED at the
  // final pose: a wrong pose that merely touches the other scan. In (0, 1].
  double min_overlap_fraction = 0.25;
  // ... or when its residual RMS exceeds this many sampling spacings: surfaces that overlap but
  // do not coincide (a good pair of range scans stays near 0.3). > 0.
  double max_residual_spacings = 0.75;

  // Throws InvalidInputError naming the field if a value is out of range.
  void Validate() const;
};

struct RegisterScansResult {
  Mesh fixed, moving;  // as read (range grids and point clouds triangulated)
  std::optional<registration::ScanInitialGuessResult> guess;  // when searched
  registration::ScanRegistrationResult registration;
  std::string gl_renderer;  // the OpenGL renderer that drew the depth images
  bool plausible = false;   // overlap and residual within RegisterScansOptions' limits
  std::string implausible_reason;  // why not, in words; empty when plausible
  double seconds = 0;       // reading to result, wall clock
};

// Whether a registration's figures can be a right pose (RegisterScansOptions' limits); the reason
// in words when not.
std::string ImplausibleReason(const registration::ScanRegistrationResult& r,
                              const RegisterScansOptions& options);

// The JSON files of a start pose (--init FILE) and of explicit views (--views FILE). Both throw
// IoError for an unreadable file and InvalidInputError naming the file and the field for bad
// content.
// {"fixed_from_moving": 4x4 row-major}, or a previous RESULT.json ({"registration": {...}}).
// The rotation part must be orthonormal within 1e-5.
Rigid3d ReadInitPose(const std::filesystem::path& path);
// A non-empty list of views, or {"views": [...]}; each
// {"direction": [dx, dy, dz], "center": [x, y, z], "half_width": w} (half_width optional, >= 0).
std::vector<registration::ScanViewSpec> ReadViews(const std::filesystem::path& path);

// Runs the pipeline. Throws InvalidInputError and IoError for bad options and files, RenderError
// when no GL context opens.
RegisterScansResult RegisterScanFiles(const RegisterScansOptions& options);

// The RESULT.json document: "registration" (pose, figures, one entry per level), "initial_guess"
// when searched, and "options" as resolved.
nlohmann::json RegisterScansJson(const RegisterScansResult& result,
                                 const RegisterScansOptions& options);

// The moving surface transformed into the fixed surface's frame (normals dropped).
Mesh AlignedMovingMesh(const RegisterScansResult& result);

}  // namespace lensqc::qc
