// The JSON files `lensqc register` reads: a start pose (--init FILE) and explicit views
// (--views FILE). Both throw IoError for an unreadable file and InvalidInputError naming the file
// and the field for bad content.
#pragma once
#include <filesystem>
#include <vector>

#include "core/rigid3.h"
#include "registration/scan_registration.h"

namespace lensqc::cli {

// {"fixed_from_moving": 4x4 row-major}, or a previous RESULT.json ({"registration": {...}}).
// The rotation part must be orthonormal within 1e-5.
Rigid3d ReadInitPose(const std::filesystem::path& path);

// A non-empty list of views, or {"views": [...]}; each
// {"direction": [dx, dy, dz], "center": [x, y, z], "half_width": w} (half_width optional, >= 0).
std::vector<registration::ScanViewSpec> ReadViews(const std::filesystem::path& path);

}  // namespace lensqc::cli
