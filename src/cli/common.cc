#include "cli/common.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

#include "cli/commands.h"
#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/check/options.h"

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

void RequireDistinctOutputs(const std::vector<NamedOutput>& outputs) {
  for (size_t i = 0; i < outputs.size(); ++i)
    for (size_t j = 0; j < i; ++j)
      if (SameFile(outputs[i].path, outputs[j].path))
        throw UsageError(Str(outputs[i].given_as, " ", outputs[i].path.string(), " is ",
                             outputs[j].given_as, " ", outputs[j].path.string(),
                             ": every output of a run must be a file of its own"));
}

void RequireWritableOutputs(const std::vector<NamedOutput>& outputs) {
  namespace fs = std::filesystem;
  std::set<fs::path> tried;  // folders already tried
  for (const NamedOutput& out : outputs) {
    const std::string name = out.given_as + " " + out.path.string();
    std::error_code ec;
    const fs::file_status st = fs::status(out.path, ec);
    if (fs::is_directory(st)) throw UsageError(name + ": is a folder; give a file name");
    if (fs::exists(st) && !fs::is_regular_file(st)) continue;  // a device: written in place
    const fs::path folder = out.path.parent_path().empty() ? fs::path(".") : out.path.parent_path();
    if (!fs::exists(folder, ec))
      throw UsageError(name + ": its folder " + folder.string() + " does not exist");
    if (!fs::is_directory(folder, ec))
      throw UsageError(name + ": " + folder.string() + " is not a folder");
    if (!tried.insert(fs::weakly_canonical(folder, ec)).second) continue;
    TemporaryFile probe(out.path);
    const int fd = ::open(probe.Path().c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0600);
    if (fd < 0)
      throw UsageError(Str(name, ": cannot write into ", folder.string(), ": ",
                           std::strerror(errno)));
    ::close(fd);
  }  // `probe` removes the file it made
}

void WriteJson(const nlohmann::json& j, const std::filesystem::path& path) {
  WriteFileAtomically(path, j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
}

}  // namespace lensqc::cli
