// Fuzzes the VCA DCS job-file reader (records, R;L pairs, the eye from DO, the frame trace with
// its counts and angles) for each eye, and the outline built from whatever trace it accepts.
#include "fuzz_input.h"
#include "qc/lens/dcs_job.h"
#include "qc/lens/frame_outline.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace lensqc;
  const auto path = fuzz::WriteInput(data, size, ".dcs");
  for (char eye : {'R', 'L', '\0'}) {
    fuzz::ExpectCleanOutcome([&] {
      const qc::DcsJob job = qc::ReadDcsJob(path, eye);
      if (!job.values.trace) return;
      const qc::Outline o = qc::PlaceOutline(
          *job.values.trace, {Vec2::Zero(), qc::FittingFromBoxCentre(job).value_or(Vec2::Zero())});
      // A trace's radii are 5..60 mm: its outline has an area and contains its centre's
      // neighbourhood only when star-shaped about it, which every accepted trace is.
      if (!(o.AreaMm2() > 0) || !o.Contains(o.centre_mm)) __builtin_trap();
    });
  }
  return 0;
}
