// JSON forms shared by qc's result files and readers and by the command line (which sits above
// qc): one figure and one 4x4 matrix writer, one JSON file reader with lensqc's errors.
#pragma once
#include <cmath>
#include <filesystem>
#include <iterator>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/errors.h"
#include "core/input_file.h"
#include "core/rigid3.h"

namespace lensqc::qc {

// A figure: JSON has no NaN or infinity, so a figure that was not computed is null.
inline nlohmann::json Num(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json();
}

// A transform as its 4x4 row-major matrix.
inline nlohmann::json RigidJson(const Rigid3d& t) {
  const Mat4 m = t.ToMatrix4();
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  return rows;
}

// nlohmann's message for a parse error, with the token it quotes ('...', the bytes it read, which
// can be a 200 MB number or a whole line of a hostile file) cut to 40 bytes like every quote in a
// lensqc message.
inline std::string JsonErrorText(const std::string& what) {
  const size_t open = what.find('\'');
  const size_t close = what.rfind('\'');
  if (open == std::string::npos || close <= open) return Excerpt(what, 400);
  return what.substr(0, open + 1) + Excerpt(std::string_view(what).substr(open + 1, close - open - 1)) +
         Excerpt(std::string_view(what).substr(close), 40);
}

// Parses JSON text from `source` (a file name for the messages). A leading UTF-8 byte-order mark
// (as some editors write) is skipped. A key that appears twice in one object is an error (JSON
// parsers differ on which one wins, and a tolerance or pose file must mean one thing). Throws
// InvalidInputError naming `source` if it is not valid JSON (numbers beyond double range
// included) or repeats a key; quoted keys and tokens are cut to 40 bytes.
inline nlohmann::json ParseJsonText(std::string text, const std::string& source) {
  if (text.rfind("\xEF\xBB\xBF", 0) == 0) text.erase(0, 3);
  std::vector<std::set<std::string>> keys;  // of each object being parsed, innermost last
  auto check_keys = [&](int, nlohmann::json::parse_event_t event, nlohmann::json& parsed) {
    using Event = nlohmann::json::parse_event_t;
    if (event == Event::object_start) {
      keys.emplace_back();
    } else if (event == Event::object_end) {
      if (!keys.empty()) keys.pop_back();
    } else if (event == Event::key && !keys.empty()) {
      const std::string key = parsed.get<std::string>();
      if (!keys.back().insert(key).second)
        throw InvalidInputError(source + ": key '" + Excerpt(key) + "' appears twice");
    }
    return true;
  };
  try {
    return nlohmann::json::parse(text, check_keys);
  } catch (const nlohmann::json::exception& e) {
    throw InvalidInputError(source + ": not valid JSON: " + JsonErrorText(e.what()));
  }
}

// Parses a JSON file of `kind` (ParseJsonText). Throws IoError naming the file if it is missing, a
// folder, not a regular file, larger than the kind allows or unreadable; InvalidInputError as
// ParseJsonText.
inline nlohmann::json ReadJsonFile(const std::filesystem::path& path,
                                   const InputKind& kind = input_kind::kJson) {
  std::ifstream in = OpenForReading(path, kind);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw IoError(path.string() + ": read error");
  return ParseJsonText(std::move(text), path.string());
}

}  // namespace lensqc::qc
