// The lab's job as an input of the check (issue 30, docs/job-files.md): a DCS job file
// (qc/lens/dcs_job.h) read for one eye sets the check's job id, refractive index and lens type,
// records the prescription, and its frame trace placed at the fitting position becomes the
// judged area (the edged lens).
//
// Precedence: the job first, then --options, the tolerance file, the command line (and a batch
// manifest's cells): an entry point applies the job to fresh options (ApplyJobFile) before any
// other source. The check itself (JobStage) reads the file again for what it records: which of
// the job's values the check kept, the labels it does not use (raw), the prescription and the
// outline.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "qc/lens/dcs_job.h"
#include "qc/lens/frame_outline.h"
#include "qc/lens/lens_power.h"

namespace lensqc::qc {

struct CheckOptions;

// One option a job label sets.
struct JobValue {
  std::string option;  // the option's canonical name ("refractive_index")
  std::string label;   // the DCS label as written ("LIND")
  long line = 0;       // its line in the job file
  std::string value;   // the option's text ("1.600", "progressive")
  bool kept = true;    // false: a later source (--options, tolerances, command line) overrode it
};

// What the check took from the job and what it left (result.json "job").
struct JobResult {
  std::string path;     // the job file
  char eye = 'R';       // the eye read
  std::string job_id;   // JOB
  std::vector<JobValue> values;
  // SPH CYL AX [ADD] for the eye (the struct --rx fills); the lens's power is judged against it
  // only with the other surface (--front-radius-mm) and no --rx or --rx-compensated.
  std::optional<Prescription> prescription;
  bool prescription_used = false;    // the lens-power stage judges against it
  std::optional<double> prism_dpt, prism_base_deg;  // PRVM, PRVA: the prescribed prism
  std::vector<DcsRecord> unused;     // records the reader does not interpret, as written
  size_t unused_labels = 0;          // distinct such labels
  std::vector<std::string> notes;    // the reader's and this stage's, for the log and result.json
  // The edged lens: the trace placed at the fitting position and grown by the edge margin.
  std::optional<Outline> outline;
  Vec2 fitting_mm = Vec2::Zero();    // where the fitting point lies in the design frame
  std::string fitting_source;        // "--fitting-mm", "the PRP"
  std::optional<Vec2> fitting_from_box_centre_mm;  // from the job's labels, when they give it
  double outline_area_mm2 = 0;       // its area
  double covered_fraction = 0;       // of its area, by the measured points (the coverage stage)
};

// The eye option as the reader takes it: 'R', 'L', or 0 (the one DO names).
char EyeOf(const CheckOptions& options);
// The same from the option's text ("R", "L", "do"), checked by the options table (an error
// names `label`, "--eye").
char EyeLetter(const std::string& text, const std::string& label = "--eye");

// The options the job's labels set, in order (JOB -> job, LIND -> refractive_index, LTYPE ->
// lens_type where lensqc has the type). The job file and the eye are options of their own, set
// by the caller.
std::vector<JobValue> JobValuesOf(const DcsJob& job);

// Reads `path` for `eye` ('R', 'L', 0: DO's) and sets `options` from it through the options table
// (a value the table refuses is an error naming the file, the line and the label). Call it on
// fresh options, before every other source. Throws IoError / InvalidInputError.
// With `only_defaults` (a batch, whose command-line options are the base of every lens) a value
// is set only where `options` still holds CheckOptions' default for it: what the command line
// set stays, as if it had been applied after the job.
void ApplyJobFile(const std::filesystem::path& path, char eye, CheckOptions& options,
                  bool only_defaults = false);

// The check's job stage: reads options.job_file for the eye and records what came from it
// (JobValue::kept by comparing each value with `options`), logging the values taken and the count
// of unused labels; places the judged area: the job's trace for the eye with its fitting point
// at --fitting-mm, else the PRP (`prp_mm`, as the inputs stage resolved it), offset from the box
// centre by the job's labels (FittingFromBoxCentre) where they give it, grown by
// --edge-margin-mm. Without a trace for the eye there is no outline (a note says so; the check
// then judges the clear aperture). Throws like ReadDcsJob, and InvalidInputError for a
// --fitting-mm that is not X,Y.
JobResult JobStage(const CheckOptions& options, const Vec2& prp_mm);

// result.json "job".
nlohmann::json JobJson(const JobResult& job);

}  // namespace lensqc::qc
