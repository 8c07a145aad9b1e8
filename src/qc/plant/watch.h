// The measuring station's hot folder (`lensqc watch`): every measurement file that appears in a
// folder is checked with the design it maps to, on one warm thread (its EGL context and the
// prepared designs live as long as the watch), into the same output layout and history as a
// batch (station.h: one code path for both).
//
// Arrival: a file renamed into the folder (inotify IN_MOVED_TO) is complete and taken at once. A
// file written and closed in the folder (IN_CLOSE_WRITE), and every file already there at the
// start, is taken once its size and last change have stayed the same for `settle_s` seconds (a
// writer may append to it again, or still have it open), so a file written in several appends is
// checked once, whole. Hidden files (a writer's temporaries, names starting with '.') and
// folders are never taken.
//
// Names are data. A file that cannot be checked (its name is no valid lens id or maps to no
// design, it is not a regular file, not a measurement, or its check ends in verdict error) is
// reported and moved into DIR/rejected/ beside a "<name>.reason.txt"; it is never retried unless
// it arrives again. A file checked is moved to DIR/done/ (or WatchOptions::done_dir; left in
// place with keep_measured, or with a warning when it cannot be moved). Nothing outside the
// watched folder, the output folder and the done folder is written, moved or removed.
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "qc/plant/batch.h"
#include "qc/check/check.h"
#include "qc/plant/station.h"

namespace lensqc::qc {

// How an arriving file name becomes a lens.
//  - With a manifest: the lens whose `measured` column has this file name (its last path
//    component; the folder part of the column is not used) gets its lens_id, design and
//    per-lens options from that line.
//  - With one design: every file; with several: the design whose file name without extension
//    (its stem) followed by '-', '_' or '.' begins the file's name, the longest such stem if
//    several do. The lens id is the file's name without its extension.
// The measurement's extension must be .xyz, .csv or .ply (any case) in both cases.
class LensMapper {
 public:
  // Exactly one of `manifest` and `designs` is non-empty. Throws InvalidInputError for two
  // manifest lines naming the same file, two designs with the same stem (ignoring case), or
  // neither or both given.
  LensMapper(std::vector<ManifestEntry> manifest, std::vector<std::filesystem::path> designs);

  enum class Kind {
    kLens,    // `entry` is the lens (measured = DIR / name)
    kIgnore,  // hidden: not a measurement, left alone
    kReject,  // `reason` says why it cannot be checked
  };
  struct Mapping {
    Kind kind = Kind::kReject;
    ManifestEntry entry;
    std::string reason;
  };
  // The lens of the file `name` (a bare file name) that arrived in `dir`.
  Mapping Map(const std::string& name, const std::filesystem::path& dir) const;

  // Every design a lens may use (for preparing them before the first file arrives).
  std::vector<std::filesystem::path> Designs() const;

 private:
  std::vector<ManifestEntry> manifest_;
  std::vector<std::filesystem::path> designs_;
};

// `name` with every byte that is not printable ASCII written as \xNN, for messages and logs.
std::string PrintableName(const std::string& name);

// Moves `from` into `to_dir` (created) under `name`, or with "~2", "~3", ... appended when that
// is taken (never replacing a file, nor one that appears meanwhile). Returns the new path; empty
// when `from` vanished first. Throws IoError when it cannot be moved (then it is where it was).
std::filesystem::path MoveWithoutReplacing(const std::filesystem::path& from,
                                           const std::filesystem::path& to_dir,
                                           const std::string& name);

// Moves `dir`/`name` into `dir`/rejected/ (created) under its own name, or with "~2", "~3", ...
// appended when that is taken (never replacing a file), and writes "<moved name>.reason.txt"
// beside it with the original name, the time and the reason. Returns the new path; empty when
// the file vanished first. Throws IoError when it cannot be moved.
std::filesystem::path MoveAside(const std::filesystem::path& dir, const std::string& name,
                                const std::string& reason);

struct WatchOptions {
  std::filesystem::path dir;          // the watched folder (must exist)
  std::vector<ManifestEntry> manifest;  // lenses by measured file name (ReadManifest), or
  std::vector<std::filesystem::path> designs;  // designs by stem (see LensMapper)
  CheckOptions defaults;              // options of every lens (paths and lens id are ignored)
  std::filesystem::path out_dir;      // output folder (created): OUT/lenses/<lens_id>, as batch
  std::filesystem::path db_path;      // history database; empty: out_dir / "history.sqlite"
  // Other files the watch reads (the manifest, a tolerance file), with how they were given: none
  // may lie in the watched folder (it would be taken as a measurement).
  std::vector<NamedInput> other_inputs;
  double settle_s = 2.0;              // quiet time (same size and last change) a file written
                                      // in the folder or found at the start needs (>= 0)
  std::string lensqc_version = LENSQC_VERSION;  // goes into the history key
  // A checked (or skipped, already checked) file is moved to done_dir (empty: dir / "done"),
  // under its name or with "~2", ... appended (MoveWithoutReplacing); one that cannot be moved
  // stays, with a warning. keep_measured leaves every checked file where it is.
  std::filesystem::path done_dir;
  bool keep_measured = false;
  std::filesystem::path DoneDir() const;
  const std::atomic<bool>* stop = nullptr;  // when set true, the watch ends after the lens in
                                            // progress
  // Called once, when the designs are prepared and the folder is watched (before the files
  // already there are taken), with how many designs were prepared and files found.
  std::function<void(size_t designs_prepared, size_t files_found)> on_ready;
  // Throws InvalidInputError naming the option.
  void Validate() const;
};

enum class WatchOutcome {
  kChecked,   // checked now; a row in the history
  kSkipped,   // its folder already holds this check (same files and options)
  kRejected,  // could not be checked: moved aside (a row too when its check ended in error)
};
const char* ToString(WatchOutcome outcome);

// What became of one file.
struct WatchFileResult {
  std::string file_name;              // as it arrived (the user's bytes)
  WatchOutcome outcome = WatchOutcome::kRejected;
  BatchLensResult lens;               // the lens and its row (empty lens_id: none)
  std::string reason;                 // kRejected: why
  std::filesystem::path moved_to;     // kRejected: where the file went (empty: it vanished or
                                      // could not be moved, see reason)
  std::filesystem::path done_to;      // checked or skipped: where the file went (empty: left)
  double latency_s = 0;               // from its arrival (last change, or the watch's start for
                                      // a file found there) to its verdict recorded
  double station_s = 0;               // the station's work on it (hash, check, outputs, row)
  LensTimes times;                    // where that went, for a lens that was looked up or checked
};

struct WatchResult {
  size_t checked = 0, skipped = 0, rejected = 0;
  size_t pass = 0, fail = 0, indeterminate = 0;  // of checked and skipped
  size_t designs_prepared = 0;
  std::filesystem::path db_path, rejects_log;
};

// Watches until `options.stop` becomes true (checked between lenses and while idle, at least
// every 0.25 s). `on_file` is called after each file, on the watch's thread. After each lens
// checked or skipped, OUT/summary.csv, summary.json and index.html show the lenses of this watch
// (WriteBatchOutputs), and its file is moved to the done folder (WatchOptions::done_dir). Every rejected file
// also gets a line in OUT/rejects.csv (utc, file, moved_to, reason). Throws InvalidInputError for
// invalid options or an output over an input (the history or output folder inside the watched
// folder, the watched folder inside OUT/lenses, a design, manifest or tolerance file inside the
// watched folder), before anything is written; IoError when the folder cannot be watched or the
// history cannot be written.
WatchResult RunWatch(const WatchOptions& options,
                     const std::function<void(const WatchFileResult&)>& on_file = {});

}  // namespace lensqc::qc
