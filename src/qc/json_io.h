// JSON forms shared by qc's result files and readers and by the command line (which sits above
// qc): one 4x4 matrix writer, one JSON file reader with lensqc's errors.
#pragma once
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/rigid3.h"

namespace lensqc::qc {

// A transform as its 4x4 row-major matrix.
inline nlohmann::json RigidJson(const Rigid3d& t) {
  const Mat4 m = t.ToMatrix4();
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  return rows;
}

// Parses a JSON file. Throws IoError naming it if it is missing, a folder or unreadable;
// InvalidInputError naming it if it is not valid JSON (numbers beyond double range included).
inline nlohmann::json ReadJsonFile(const std::filesystem::path& path) {
  std::ifstream in = OpenForReading(path);
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw InvalidInputError(path.string() + ": not valid JSON: " + e.what());
  }
}

}  // namespace lensqc::qc
