// The lab's job as the Vision Council's Data Communication Standard (VCA DCS) writes it: a job
// file of `LABEL=value` records, `R;L` pairs for the two eyes, and the frame trace (`TRCFMT`
// followed by `R` records of radii). The reader is self-contained (issue 30, first part): it
// reads and checks the records and the trace; nothing of the check uses it yet.
//
// What is read and how (docs/job-files.md says the same for users):
// - One record per line; "\n", "\r\n" and a lone "\r" end a line; a UTF-8 byte-order mark at the
//   start, blank lines and the DCS framing characters FS, GS, RS (0x1C-0x1E) at a line's ends are
//   skipped. Spaces and tabs around a label and around each `;` field are trimmed.
// - Labels are matched without regard to case (DCS writes them upper case; `sph=` is read as
//   `SPH=`); the raw records keep each label as written, with its line number.
// - A per-eye value is `R;L` (right first) or one value for both eyes; an empty field or `?` is
//   no value. An `R;L` pair without a value for the eye asked is an error.
// - Bounded: a file over 16 MiB, a trace of more than 100 000 points or more than 400 000 records
//   is refused; nothing larger than the file is held.
// Every error is an InvalidInputError "FILE:LINE: LABEL: what is wrong" (IoError for a file that
// cannot be read or is too large).
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <istream>
#include <optional>
#include <string>
#include <vector>

#include "qc/lens/standards.h"

namespace lensqc::qc {

inline constexpr std::uintmax_t kDcsMaxBytes = 16ull << 20;  // 16 MiB
inline constexpr size_t kDcsMaxTracePoints = 100000;         // per trace
inline constexpr size_t kDcsMaxRecords = 400000;

// One record as the file gives it.
struct DcsRecord {
  std::string label;  // as written (trimmed; case kept)
  std::string value;  // everything after the first '=', trimmed
  long line = 0;      // 1-based line number
  bool used = false;  // interpreted by the reader (else kept only)
};

// A frame trace (TRCFMT format 1: ASCII radii in 0.01 mm), for one eye, in the design frame's
// orientation: the lens seen from the front, angle 0 at 3 o'clock, counter-clockwise (TABO), so
// that the right eye's nasal side is at +x and the left eye's at -x. Radii are from the trace's
// centre (the frame's box centre for a centred trace).
struct DcsTrace {
  char eye = 'R';                  // 'R' or 'L': the eye this outline is for
  char kind = 'F';                 // TRCFMT's last field: F frame, P pattern, D demo lens
  bool equiangular = true;         // 'E' (angles 360 i / N) or 'U' (angles from A records)
  bool mirrored = false;           // TRCFMT eye 'B': the left eye's outline mirrored from it
  std::vector<double> radius_mm;   // N radii
  std::vector<double> angle_deg;   // N angles, increasing in [0, 360)
  long line = 0;                   // the TRCFMT record's line
};

// The values of one eye; absent where the job gives none.
struct DcsEyeValues {
  std::optional<double> sphere_dpt;      // SPH
  std::optional<double> cylinder_dpt;    // CYL (sign as written)
  std::optional<double> axis_deg;        // AX, TABO degrees
  std::optional<double> addition_dpt;    // ADD
  std::optional<double> prism_dpt;       // PRVM, prescribed prism magnitude
  std::optional<double> prism_base_deg;  // PRVA, its base angle (TABO degrees; not verified)
  std::optional<double> index;           // LIND
  std::optional<std::string> lens_type_code;  // LTYPE as written, upper case ("PR")
  std::optional<LensType> lens_type;     // LTYPE mapped where lensqc has the type (SV, PR)
  std::optional<double> distance_pd_mm;  // IPD, monocular distance PD
  std::optional<double> near_pd_mm;      // NPD, monocular near PD
  std::optional<double> segment_height_mm;  // SEGHT
  std::optional<double> oc_height_mm;       // OCHT
  std::optional<double> box_width_mm;    // HBOX
  std::optional<double> box_height_mm;   // VBOX
  std::optional<DcsTrace> trace;         // TRCFMT + R (+ A)
};

struct DcsJob {
  std::string path;                 // the file as named in messages
  std::string job;                  // JOB; empty when absent
  std::string eyes_to_process;      // DO as written upper case: "R", "L", "B", "N"; "" absent
  char eye = 'R';                   // the eye whose values `values` are
  DcsEyeValues values;              // for `eye`
  std::optional<double> bridge_mm;  // DBL (one value for the frame)
  std::vector<DcsRecord> records;   // every record, in file order
  size_t unused_labels = 0;         // distinct labels (upper case) the reader does not interpret
  std::vector<std::string> notes;   // what a log should say (an unmapped LTYPE, a missing trace)
};

// Reads `path` for the eye `eye` ('R' or 'L'), or with eye 0 the one eye DO names (an error when
// DO is absent or names both). Throws IoError for a file that cannot be read or is over
// kDcsMaxBytes, InvalidInputError for its content.
DcsJob ReadDcsJob(const std::filesystem::path& path, char eye = 0);

// The same from a stream, `name` standing for the file in messages; reads at most kDcsMaxBytes
// (more is an InvalidInputError, read no further).
DcsJob ParseDcsJob(std::istream& in, const std::string& name, char eye = 0);

}  // namespace lensqc::qc
