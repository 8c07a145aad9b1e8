// The files of a check's output folder (written by WriteCheckOutputs, declared in check.h), and
// the correction surface written with them (`--correction-out`).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "qc/check/check.h"
#include "qc/check/correction.h"

namespace lensqc::qc {

// report.png, deviations.csv and result.json in `dir`: what WriteCheckOutputs writes (an error
// result only result.json; the other two are then removed), so that a caller can refuse an
// output folder where one of them is an input before the check runs.
std::vector<std::filesystem::path> CheckOutputPaths(const std::filesystem::path& dir);

// The reason of a check's verdict in people's words, one line each: the gates that rule a verdict
// out and every criterion that did not pass, with criterion names and units (ReasonLines,
// verdict_text.h: the batch index's words, issue 33.5), never result.json's snake_case keys; an
// error's message as it is. The report's header and the check's console line.
std::vector<std::string> ReasonInWords(const CheckResult& r);

// The correction surface of one check (`--correction-out`), as WriteCheckOutputs writes it with
// the folder's files and records it in result.json under "correction".
struct CorrectionFile {
  std::filesystem::path path;       // where it goes
  std::optional<std::string> text;  // the DCS file; none: this run has no correction, and an
                                    // earlier file at `path` is removed with the run's writes
  std::string note;                 // why there is none (empty when written)
  CorrectionGrid grid;              // node counts and largest correction (when written)
};

// The correction of `r` for `path`. Written only for a lens that reached a verdict (pass, fail or
// indeterminate by its criteria) on a registration the gates accept: coverage sufficient, pose
// plausible, final fit converged, a Zernike fit of the deviation. Its nodes are the design's sag
// minus the series over the nodes the measurement covers (a used point within the coverage
// spacing, MeasuredArea); '?' elsewhere. Otherwise `text` is empty and `note` says why.
CorrectionFile MakeCorrectionFile(const CheckResult& r,
                                  const std::filesystem::path& path,
                                  const CorrectionOptions& options = {});

// WriteCheckOutputs (check.h) with the correction file, if given, as one of the run's files:
// written to a temporary name with the others and renamed just before result.json; when the run
// has none, an earlier file at its path is moved aside with the earlier maps and deleted, so the
// folder and the correction path tell one story. result.json records it under "correction".
void WriteCheckOutputs(const CheckResult& result,
                       const std::filesystem::path& dir,
                       const CorrectionFile* correction);

}  // namespace lensqc::qc
