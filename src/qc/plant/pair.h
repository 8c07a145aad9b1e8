// A pair of lenses of one job (issue 30): the right and the left lens's prism at their PRPs,
// judged together as ANSI Z80.1 judges a pair of spectacles: the vertical prism imbalance (the
// difference of the two lenses' vertical prism, at most 0.33 prism dioptres) and the horizontal
// (the two lenses' base-in prism added, base out negative, at most 0.67 prism dioptres in all),
// each after the prescribed prism is subtracted. Prism both lenses share (yoked prism-thinning:
// equal base-down prism in both) cancels in the vertical difference and is not counted.
//
// The prism of a lens is the check's lens-power figure (result.json lens_power.prism_dpt and
// prism_base_deg: the made lens's prism at the PRP from both surfaces, issue 29); the prescribed
// prism is the job's (result.json job.prism_dpt, prism_base_deg: PRVM, PRVA), 0 without one.
// Base angles are TABO degrees in the design frame (the lens seen from the front, +x at 3
// o'clock): the right eye's nasal side at +x, the left eye's at -x (docs/job-files.md).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>
#include <nlohmann/json_fwd.hpp>

#include "qc/lens/criteria.h"
#include "qc/lens/lens_power.h"

namespace lensqc::qc {

// One lens of a pair as its check's result.json gives it.
struct PairLens {
  std::filesystem::path dir;          // the check's output folder
  std::string lens_id;
  std::string job;                    // the job id (options.job), "" when none
  char eye = 'R';                     // 'R' or 'L'
  Verdict verdict = Verdict::kError;  // the lens's own verdict
  std::optional<Prism> prism;         // the made lens's prism at the PRP; none: not determined
  Prism prescribed;                   // the job's prescribed prism (0 without)
};

// ANSI Z80.1-2015's pair limits (prism dioptres).
struct PairOptions {
  double vertical_limit_dpt = 0.33;    // vertical imbalance
  double horizontal_limit_dpt = 0.67;  // horizontal, in all
};

struct PairResult {
  std::string job;
  PairLens right, left;
  // The lens's prism minus its prescribed prism, (horizontal base in, vertical base up) Δ.
  std::optional<Vec2> right_error_dpt, left_error_dpt;
  double vertical_imbalance_dpt = 0;    // |right vertical - left vertical|
  double horizontal_imbalance_dpt = 0;  // |right base in + left base in|
  PairOptions limits;
  Verdict verdict = Verdict::kIndeterminate;  // of the pair's prism only
  std::string reason;
};

// A lens's prism error as (base in, base up) prism dioptres for `eye` ('R' or 'L'): the made
// prism minus the prescribed, the horizontal component turned so that base in (towards the nose:
// +x for R, -x for L) is positive.
Vec2 BaseInUpError(const Prism& made, const Prism& prescribed, char eye);

// Judges the pair: pass when both imbalances are within their limits, fail when one is not,
// indeterminate when a lens's prism was not determined. Throws InvalidInputError for two lenses
// that are not a pair: not one R and one L, or of two different jobs.
PairResult JudgePair(const PairLens& right, const PairLens& left, const PairOptions& limits = {});

// Reads `dir`/result.json of a check (the eye: the job's, else `eye`, which may be 0). Throws IoError /
// InvalidInputError naming the file.
PairLens ReadPairLens(const std::filesystem::path& dir, char eye);

// The pair as JSON: job, verdict, reason, the imbalances (null when a prism was not determined),
// the limits, the standard, and "right"/"left" (lens id, eye, verdict, prism, prescribed prism,
// error). pair.json's content and a batch's summary.json "pairs" entry.
nlohmann::json PairJson(const PairResult& pair);

// pair.json, written atomically. Throws IoError.
void WritePairJson(const PairResult& pair, const std::filesystem::path& path);

// A batch's pairs.csv: a header and one row per pair (job, both lens ids, verdict, the two
// imbalances and their limits, each lens's base-in and base-up error, reason, folder relative to
// the batch's output folder: pairs/<R>+<L>). An empty imbalance: a prism not determined.
std::string PairsCsv(const std::vector<PairResult>& pairs);

// A pair's folder relative to a batch's output folder: pairs/<R lens id>+<L lens id>.
std::filesystem::path PairFolder(const PairResult& pair);

// The pairs among check outputs (a batch's lens folders): a folder whose result.json has a job
// section naming eye R or L and a job id joins that job; a job with exactly one R and one L lens
// is judged as a pair (ReadPairLens with eye 0: the job's eye only). A job with more lenses of
// one eye is no pair (a note says so); folders without a job are left out. In folder order.
std::vector<PairResult> FindPairs(const std::vector<std::filesystem::path>& dirs,
                                  std::vector<std::string>& notes);

// One line for the batch index: "pair 4711 (L1 R, L2 L): pass, vertical imbalance 0.000 ...".
std::string PairLine(const PairResult& pair);

}  // namespace lensqc::qc
