// lensqc pair: the right and the left lens of one job (two check outputs) judged as a pair: the
// vertical and horizontal prism imbalance at their PRPs (ANSI Z80.1), written to pair.json.
#include <iomanip>
#include <iostream>

#include "cli/commands.h"
#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "qc/plant/pair.h"

namespace lensqc::cli {

int RunPair(const std::vector<std::string>& argv) {
  Args args("pair",
            "Judges two lenses of one job as a pair: the vertical prism imbalance at their PRPs\n"
            "(ANSI Z80.1: at most 0.33 prism dioptres) and the horizontal prism in all (at most\n"
            "0.67), the job's prescribed prism subtracted; prism both lenses share (yoked\n"
            "prism-thinning) is not counted. Reads each folder's result.json (lensqc check with\n"
            "--front-radius-mm: the made lens's prism at the PRP) and writes pair.json into --out.\n"
            "Exit code: 0 pass, 1 fail or indeterminate, 2 the pair could not be judged.");
  args.Option("right", "DIR", "the right lens's check output folder (its result.json)")
      .Option("left", "DIR", "the left lens's check output folder (its result.json)")
      .Option("out", "DIR", "folder pair.json is written into (created)");
  AddLoggingOptions(args);
  if (!args.Parse(argv)) return kExitOk;
  ApplyLoggingOptions(args);
  for (const char* needed : {"right", "left", "out"})
    if (!args.Has(needed)) throw UsageError(Str("pair needs --", needed, " DIR"));
  const qc::PairLens right = qc::ReadPairLens(args.Get("right"), 'R');
  const qc::PairLens left = qc::ReadPairLens(args.Get("left"), 'L');
  const qc::PairResult p = qc::JudgePair(right, left);
  const std::filesystem::path out = args.Get("out");
  EnsureDirectory(out);
  qc::WritePairJson(p, out / "pair.json");
  std::cout << std::fixed << std::setprecision(3) << "pair " << (p.job.empty() ? "(no job)" : p.job)
            << " (" << right.lens_id << " R, " << left.lens_id << " L): " << ToString(p.verdict)
            << "\n  " << p.reason << "\n  " << (out / "pair.json").string() << "\n";
  return p.verdict == Verdict::kPass ? kExitOk : kExitFail;
}

}  // namespace lensqc::cli
