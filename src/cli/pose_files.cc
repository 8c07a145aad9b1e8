#include "cli/pose_files.h"

#include <cmath>
#include <nlohmann/json.hpp>

#include "cli/common.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/lens/json_io.h"

namespace lensqc::cli {

Rigid3d ReadInitPose(const std::filesystem::path& path) {
  nlohmann::json j = qc::ReadJsonFile(path);
  if (!j.contains("fixed_from_moving") && j.contains("registration"))
    j = j["registration"];  // a previous RESULT.json can seed the next run
  if (!j.contains("fixed_from_moving") || !j["fixed_from_moving"].is_array() ||
      j["fixed_from_moving"].size() != 4)
    throw InvalidInputError(path.string() + ": expected {\"fixed_from_moving\": 4x4 row-major}");
  Mat4 m;
  for (int r = 0; r < 4; ++r) {
    const nlohmann::json& row = j["fixed_from_moving"][r];
    if (!row.is_array() || row.size() != 4)
      throw InvalidInputError(
          Str(path.string(), ": fixed_from_moving row ", r, " needs 4 numbers"));
    for (int c = 0; c < 4; ++c) {
      if (!row[c].is_number())
        throw InvalidInputError(
            Str(path.string(), ": fixed_from_moving[", r, "][", c, "] is not a number"));
      m(r, c) = row[c].get<double>();
      if (!std::isfinite(m(r, c)))  // JSON has no inf, but 1e999 parses to it
        throw InvalidInputError(
            Str(path.string(), ": fixed_from_moving[", r, "][", c, "] is not finite"));
    }
  }
  return Rigid3d::FromMatrix4(m, path.string() + ": fixed_from_moving", 1e-5);
}

std::vector<registration::ScanViewSpec> ReadViews(const std::filesystem::path& path) {
  nlohmann::json j = qc::ReadJsonFile(path);
  if (j.is_object() && j.contains("views")) j = j["views"];
  if (!j.is_array() || j.empty())
    throw InvalidInputError(path.string() + ": expected a non-empty list of views");
  auto vec3 = [&](const nlohmann::json& v, const std::string& what) {
    if (!v.is_array() || v.size() != 3 || !v[0].is_number() || !v[1].is_number() ||
        !v[2].is_number())
      throw InvalidInputError(path.string() + ": " + what + " must be 3 numbers");
    return Vec3(v[0].get<double>(), v[1].get<double>(), v[2].get<double>());
  };
  std::vector<registration::ScanViewSpec> views;
  for (size_t i = 0; i < j.size(); ++i) {
    const nlohmann::json& v = j[i];
    const std::string where = Str("view ", i);
    if (!v.is_object() || !v.contains("direction") || !v.contains("center"))
      throw InvalidInputError(path.string() + ": " + where + " needs \"direction\" and \"center\"");
    registration::ScanViewSpec s;
    s.direction = vec3(v["direction"], where + " direction");
    s.center = vec3(v["center"], where + " center");
    if (v.contains("half_width")) {
      if (!v["half_width"].is_number())
        throw InvalidInputError(path.string() + ": " + where + " half_width is not a number");
      s.half_width = v["half_width"].get<double>();
    }
    if (!s.direction.allFinite() || !s.center.allFinite() || s.direction.norm() == 0 ||
        !(s.half_width >= 0) || !std::isfinite(s.half_width))
      throw InvalidInputError(path.string() + ": " + where +
                              ": direction must be finite and non-zero, center finite and "
                              "half_width finite and >= 0");
    views.push_back(s);
  }
  return views;
}

}  // namespace lensqc::cli
