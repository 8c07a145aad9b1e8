#include "qc/plant/pair.h"

#include <cmath>
#include <map>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "qc/lens/json_io.h"
#include "reports/csv.h"

namespace lensqc::qc {
namespace {

// A prism from a JSON object's magnitude and base angle keys; none when either is null/absent.
std::optional<Prism> PrismOf(const nlohmann::json& object, const char* magnitude,
                             const char* base, const std::string& source) {
  if (!object.is_object() || !object.contains(magnitude) || !object.contains(base) ||
      object[magnitude].is_null() || object[base].is_null())
    return std::nullopt;
  if (!object[magnitude].is_number() || !object[base].is_number())
    throw InvalidInputError(Str(source, ": ", magnitude, " and ", base, " must be numbers"));
  return Prism{object[magnitude].get<double>(), object[base].get<double>()};
}

std::string StringOr(const nlohmann::json& object, const char* key, std::string fallback) {
  return object.is_object() && object.contains(key) && object[key].is_string()
             ? object[key].get<std::string>()
             : fallback;
}

nlohmann::json LensJson(const PairLens& l, const std::optional<Vec2>& error) {
  return {{"dir", l.dir.string()},
          {"lens_id", l.lens_id},
          {"eye", std::string(1, l.eye)},
          {"verdict", ToString(l.verdict)},
          {"prism_dpt", l.prism ? Num(l.prism->prism_dpt) : nlohmann::json()},
          {"prism_base_deg", l.prism ? Num(l.prism->base_deg) : nlohmann::json()},
          {"prescribed_prism_dpt", l.prescribed.prism_dpt},
          {"prescribed_prism_base_deg", l.prescribed.base_deg},
          {"error_base_in_dpt", error ? Num(error->x()) : nlohmann::json()},
          {"error_base_up_dpt", error ? Num(error->y()) : nlohmann::json()}};
}

}  // namespace

Vec2 BaseInUpError(const Prism& made, const Prism& prescribed, char eye) {
  const Vec2 e = made.Components() - prescribed.Components();
  return Vec2(eye == 'R' ? e.x() : -e.x(), e.y());
}

PairResult JudgePair(const PairLens& right, const PairLens& left, const PairOptions& limits) {
  if (right.eye != 'R' || left.eye != 'L')
    throw InvalidInputError(Str("pair: ", right.dir.string(), " is eye ", right.eye, " and ",
                                left.dir.string(), " eye ", left.eye, ": a pair needs R and L"));
  if (!right.job.empty() && !left.job.empty() && right.job != left.job)
    throw InvalidInputError(Str("pair: the lenses are of two jobs (", right.job, ", ", left.job,
                                ")"));
  PairResult p;
  p.job = right.job.empty() ? left.job : right.job;
  p.right = right;
  p.left = left;
  p.limits = limits;
  if (!right.prism || !left.prism) {
    p.verdict = Verdict::kIndeterminate;
    p.reason = Str("the prism at the PRP of ", !right.prism ? "the right" : "the left",
                   " lens was not determined (its check needs the other surface: "
                   "--front-radius-mm, and reference points with a PRP)");
    return p;
  }
  p.right_error_dpt = BaseInUpError(*right.prism, right.prescribed, 'R');
  p.left_error_dpt = BaseInUpError(*left.prism, left.prescribed, 'L');
  p.vertical_imbalance_dpt = std::abs(p.right_error_dpt->y() - p.left_error_dpt->y());
  p.horizontal_imbalance_dpt = std::abs(p.right_error_dpt->x() + p.left_error_dpt->x());
  const bool vertical = p.vertical_imbalance_dpt <= limits.vertical_limit_dpt;
  const bool horizontal = p.horizontal_imbalance_dpt <= limits.horizontal_limit_dpt;
  p.verdict = vertical && horizontal ? Verdict::kPass : Verdict::kFail;
  p.reason = Str("vertical prism imbalance ", Fixed(p.vertical_imbalance_dpt, 3), " (limit ",
                 limits.vertical_limit_dpt, "), horizontal ", Fixed(p.horizontal_imbalance_dpt, 3),
                 " (limit ", limits.horizontal_limit_dpt, ") prism dioptres");
  return p;
}

PairLens ReadPairLens(const std::filesystem::path& dir, char eye) {
  const std::filesystem::path file = dir / "result.json";
  const nlohmann::json j = ReadJsonFile(file);
  if (!j.is_object()) throw InvalidInputError(file.string() + ": not a check's result.json");
  PairLens l;
  l.dir = dir;
  l.lens_id = StringOr(j, "lens_id", dir.filename().string());
  l.verdict = VerdictFromString(StringOr(j, "verdict", "error"));
  const nlohmann::json none;
  const nlohmann::json& job = j.contains("job") ? j["job"] : none;
  const nlohmann::json& options = j.contains("options") ? j["options"] : none;
  l.job = StringOr(job, "job", StringOr(options, "job", ""));
  const std::string job_eye = StringOr(job, "eye", "");
  l.eye = job_eye == "R" || job_eye == "L" ? job_eye[0] : eye;  // 0: not known
  l.prism = PrismOf(j.contains("lens_power") ? j["lens_power"] : none, "prism_dpt",
                    "prism_base_deg", file.string());
  l.prescribed = PrismOf(job, "prism_dpt", "prism_base_deg", file.string()).value_or(Prism{});
  return l;
}

nlohmann::json PairJson(const PairResult& p) {
  return {{"job", p.job},
          {"verdict", ToString(p.verdict)},
          {"reason", p.reason},
          {"vertical_imbalance_dpt",
           p.right_error_dpt ? Num(p.vertical_imbalance_dpt) : nlohmann::json()},
          {"horizontal_imbalance_dpt",
           p.right_error_dpt ? Num(p.horizontal_imbalance_dpt) : nlohmann::json()},
          {"vertical_limit_dpt", p.limits.vertical_limit_dpt},
          {"horizontal_limit_dpt", p.limits.horizontal_limit_dpt},
          {"standard", "ANSI Z80.1-2015 (pair: vertical imbalance, horizontal prism in all)"},
          {"right", LensJson(p.right, p.right_error_dpt)},
          {"left", LensJson(p.left, p.left_error_dpt)}};
}

void WritePairJson(const PairResult& p, const std::filesystem::path& path) {
  WriteFileAtomically(path, PairJson(p).dump(2) + "\n");
}

std::filesystem::path PairFolder(const PairResult& p) {
  return std::filesystem::path("pairs") / (p.right.lens_id + "+" + p.left.lens_id);
}

std::string PairsCsv(const std::vector<PairResult>& pairs) {
  using reports::CsvField;
  using reports::CsvNumber;
  std::string csv =
      "job,right_lens_id,left_lens_id,verdict,vertical_imbalance_dpt,vertical_limit_dpt,"
      "horizontal_imbalance_dpt,horizontal_limit_dpt,right_error_base_in_dpt,"
      "right_error_base_up_dpt,left_error_base_in_dpt,left_error_base_up_dpt,reason,folder\n";
  for (const PairResult& p : pairs) {
    const bool judged = p.right_error_dpt && p.left_error_dpt;
    const auto number = [&](double v) { return judged ? CsvNumber(v) : std::string(); };
    csv += Str(CsvField(p.job), ",", CsvField(p.right.lens_id), ",", CsvField(p.left.lens_id), ",",
               ToString(p.verdict), ",", number(p.vertical_imbalance_dpt), ",",
               CsvNumber(p.limits.vertical_limit_dpt), ",", number(p.horizontal_imbalance_dpt), ",",
               CsvNumber(p.limits.horizontal_limit_dpt), ",",
               judged ? CsvNumber(p.right_error_dpt->x()) : "", ",",
               judged ? CsvNumber(p.right_error_dpt->y()) : "", ",",
               judged ? CsvNumber(p.left_error_dpt->x()) : "", ",",
               judged ? CsvNumber(p.left_error_dpt->y()) : "", ",", CsvField(p.reason), ",",
               CsvField(PairFolder(p).string()), "\n");
  }
  return csv;
}

std::vector<PairResult> FindPairs(const std::vector<std::filesystem::path>& dirs,
                                  std::vector<std::string>& notes) {
  std::vector<std::string> jobs;  // in the order first seen
  std::map<std::string, std::vector<PairLens>> by_job;
  for (const std::filesystem::path& dir : dirs) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(dir / "result.json", ec)) continue;
    PairLens l;
    try {
      l = ReadPairLens(dir, 0);
    } catch (const Error& e) {
      notes.push_back(Str("pairs: ", e.what()));
      continue;
    }
    if (l.job.empty() || (l.eye != 'R' && l.eye != 'L')) continue;
    if (!by_job.count(l.job)) jobs.push_back(l.job);
    by_job[l.job].push_back(std::move(l));
  }
  std::vector<PairResult> pairs;
  for (const std::string& job : jobs) {
    const std::vector<PairLens>& lenses = by_job[job];
    const PairLens* right = nullptr;
    const PairLens* left = nullptr;
    size_t rights = 0, lefts = 0;
    for (const PairLens& l : lenses) {
      (l.eye == 'R' ? right : left) = &l;
      ++(l.eye == 'R' ? rights : lefts);
    }
    if (rights == 1 && lefts == 1)
      pairs.push_back(JudgePair(*right, *left));
    else if (rights > 1 || lefts > 1)
      notes.push_back(Str("job ", job, ": ", rights, " right and ", lefts,
                          " left lenses, not one pair: not paired"));
  }
  return pairs;
}

std::string PairLine(const PairResult& p) {
  return Str("pair ", p.job, " (", p.right.lens_id, " R, ", p.left.lens_id, " L): ",
             ToString(p.verdict), ", ", p.reason);
}

}  // namespace lensqc::qc
