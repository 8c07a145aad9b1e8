#include "cli/common.h"

#include <cmath>
#include <fstream>
#include <sstream>

#include "cli/commands.h"
#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/options.h"

namespace lensqc::cli {

void AddLoggingOptions(Args& args) {
  args.Flag("quiet", "print only errors and warnings");
  args.Flag("verbose", "print debugging figures too");
}

void ApplyLoggingOptions(const Args& args) {
  if (args.GetFlag("verbose")) SetLogLevel(LogLevel::kDebug);
  if (args.GetFlag("quiet")) SetLogLevel(LogLevel::kWarning);
}

std::vector<double> ParseNumberList(const std::string& option, const std::string& text,
                                    size_t count) {
  std::vector<double> values;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, ',')) {
    const std::optional<double> v = qc::ParseDecimal(item);
    if (!v) throw UsageError("option --" + option + ": '" + item + "' is not a decimal number");
    values.push_back(*v);
  }
  if (values.empty() || (count > 0 && values.size() != count))
    throw UsageError(Str("option --", option, ": expected ",
                         count ? std::to_string(count) : std::string("some"),
                         " comma-separated numbers, got '", text, "'"));
  return values;
}

void WriteJson(const nlohmann::json& j, const std::filesystem::path& path) {
  WriteFileAtomically(path, j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
}

}  // namespace lensqc::cli
