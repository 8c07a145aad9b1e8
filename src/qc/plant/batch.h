// Factory batch QC: many lenses checked in parallel, resumable, with a history database.
//
// Inputs: a manifest CSV (ReadManifest) or a folder layout (ReadLensFolder). Each lens runs the
// per-lens check (check.h) on a worker thread that owns its own EGL context and depth renderer;
// a design shared by many lenses is read, hashed and tessellated once (a cache keyed by design
// path, face and SHA-256). Each lens's outputs go to OUT/lenses/<lens_id>/; a row goes into the
// history (history.h) after them. A lens is skipped unless forced when its folder holds the
// outputs of an earlier check with the same key (lens id, both files' SHA-256, and the hash of the
// lensqc version with every resolved option, registration options included), which is also how
// an interrupted batch resumes; reuse_older_results skips on the lens id and files alone. At
// the end: a thumbnail of every lens's deviation map (one colour scale for the batch unless
// per_lens_scale), summary.csv, summary.json and index.html in OUT (reports/index_html.h: the
// scale drawn, the reason in words, when each lens was checked, a filter). Results of a lens do
// not depend on the number of workers.
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/atomic_file.h"
#include "qc/check/check.h"
#include "qc/plant/history.h"
#include "qc/plant/pair.h"

namespace lensqc::qc {

// One lens to check. Options the manifest does not set take the batch defaults.
struct ManifestEntry {
  std::string lens_id;             // safe folder name (ValidateLensId)
  long line = 0;                   // line of the manifest (0 for a folder layout)
  std::filesystem::path design;    // resolved against the manifest's folder
  std::filesystem::path measured;  // resolved against the manifest's folder
  // Per-lens options: canonical option name (qc/check/options.h) -> the cell's text, already checked
  // ("off" for a disabled tolerance); a relative file (fixture, reference_points) resolved
  // against the manifest's folder, as design and measured are.
  std::map<std::string, std::string> options;
};

// The manifest's own columns, the lens and its two files: every one required, in any order. The
// one list of them (the reader, the help and `lensqc tables manifest` read it).
struct ManifestFileColumn {
  std::string_view name;
  std::string_view rule;  // the allowed values in words
  std::string_view doc;   // one line of help
};
const std::vector<ManifestFileColumn>& ManifestFileColumns();

// The manifest's columns: ManifestFileColumns(), then every option the options table offers in a
// manifest (by canonical name; old names are accepted too).
std::vector<std::string> ManifestColumns();

// Reads a manifest: CSV with a header line naming columns of ManifestColumns(); fields may be
// double-quoted (RFC 4180); a UTF-8 byte-order mark is skipped and CR, LF or CRLF end lines; blank
// lines and lines starting with '#' are ignored; empty option cells take the defaults; tolerances
// accept "off". Numbers are decimal only. Relative paths resolve against the manifest's folder.
// Throws IoError if unreadable; InvalidInputError "path:line: message" for unknown, missing or
// repeated columns, a wrong number of fields, bad or out-of-range values (naming the column),
// unsafe or duplicate lens ids (also ids differing only in case, which collide on
// case-insensitive file systems), or no lenses.
std::vector<ManifestEntry> ReadManifest(const std::filesystem::path& csv_path);

// Reads a folder layout: every subfolder DIR/<lens_id>/ holding one design (design.step,
// design.stp, design.iges or design.igs) and one measurement (measured.xyz, measured.csv or
// measured.ply), in name order. A subfolder without them still becomes a lens (it is reported as
// not checkable, with the missing file named). Throws IoError if DIR is unreadable;
// InvalidInputError for an unsafe folder name, several candidate files of one kind (design.step
// and design.stp, or two measurements), or no subfolders. A STEP design is taken before an IGES
// one beside it, with a warning in the log.
std::vector<ManifestEntry> ReadLensFolder(const std::filesystem::path& dir);

// Throws InvalidInputError with a clear message unless `id` is a safe folder name: 1 to 64 of
// letters, digits, '.', '_' and '-', starting with a letter or digit (so never ".", "..", a path,
// hidden, or a device name with a separator).
void ValidateLensId(const std::string& id);

// The check options of one lens: `defaults` with the entry's paths, id and overrides.
CheckOptions OptionsForEntry(const ManifestEntry& entry, const CheckOptions& defaults);

struct BatchOptions {
  CheckOptions defaults;             // options of every lens (paths and lens id are ignored)
  std::filesystem::path out_dir;     // output folder (created)
  // History database: an SQLite file, or a postgresql:// (postgres://) URL for many stations;
  // empty: out_dir / "history.sqlite".
  std::filesystem::path db_path;
  int jobs = 0;                      // worker threads; 0 or more than the cores: all cores
  bool force = false;                // re-check lenses found in the history
  // Skip a lens whose folder holds an earlier check of the same lens id and files whatever the
  // lensqc version and options of that check (a lab keeping older results on purpose).
  bool reuse_older_results = false;
  // The lensqc version that goes into the history key; tests set another to play an upgrade.
  std::string lensqc_version = LENSQC_VERSION;
  // The folder layout the lenses were read from (ReadLensFolder), if any: out_dir may be neither
  // it nor inside it (a second run would read out_dir/lenses as a lens).
  std::filesystem::path lens_folder;
  // Other files the batch was made from (the manifest, a tolerance file), with how they were
  // given; like every lens's files, no output may replace one.
  std::vector<NamedInput> other_inputs;
  // Each thumbnail on its own deviation colour scale (at least +-PV tolerance / 2, symmetric)
  // instead of one scale for the whole batch (the default: colours compare across lenses).
  bool per_lens_scale = false;
  int thumbnail_px = 160;            // thumbnail width = height
  const std::atomic<bool>* stop = nullptr;  // when set true, no further lens is started

  // Throws InvalidInputError naming the field.
  void Validate() const;
};

enum class LensStatus {
  kChecked,  // checked in this run
  kSkipped,  // found in the history with the same inputs and options
  kNotRun,   // the batch was stopped before this lens
};
const char* ToString(LensStatus s);

struct BatchLensResult {
  std::string lens_id;
  LensStatus status = LensStatus::kNotRun;
  HistoryRecord record;               // the history row (for kNotRun: only key.lens_id)
  bool older_result = false;          // skipped by reuse_older_results: that row has another key
  std::filesystem::path output_dir;   // OUT/lenses/<lens_id>
  bool has_thumbnail = false;         // thumb.png written
  // The thumbnail's colour scale, deviation um at its blue and red ends; NaN without thumbnail.
  double thumbnail_min_um = std::numeric_limits<double>::quiet_NaN();
  double thumbnail_max_um = std::numeric_limits<double>::quiet_NaN();
  bool outputs_current = false;       // the folder holds this row's outputs (the index links them)
  std::optional<Disposition> disposition;  // the row's latest disposition (issue 32), if any
};

// Progress after each lens, for a progress bar or log lines.
struct BatchProgress {
  size_t total = 0;        // lenses in the batch
  size_t done = 0;         // checked + skipped so far
  size_t checked = 0, skipped = 0;
  size_t failed = 0;         // verdict fail so far
  size_t indeterminate = 0;  // verdict indeterminate so far
  size_t errors = 0;       // could not be checked so far
  double elapsed_seconds = 0;
  double lenses_per_minute = 0;  // checked lenses per minute of elapsed time
  double eta_seconds = 0;        // at that rate; NaN before the first check
  const BatchLensResult* last = nullptr;  // the lens just finished
};
using ProgressCallback = std::function<void(const BatchProgress&)>;

struct BatchResult {
  std::vector<BatchLensResult> lenses;  // in manifest order
  size_t pass = 0, fail = 0, indeterminate = 0, errors = 0;  // over checked and skipped
  size_t checked = 0, skipped = 0, not_run = 0;
  size_t designs_prepared = 0;    // distinct designs read and tessellated
  bool stopped = false;           // the stop flag ended the batch early
  int jobs = 0;                   // worker threads used
  int jobs_capped_from = 0;       // the jobs asked for when more than the cores, else 0
  bool reuse_older_results = false;  // as in the options
  double seconds = 0;             // whole batch
  double check_seconds = 0;       // checking (without summary, thumbnails, index)
  std::filesystem::path summary_csv, summary_json, index_html;
  std::filesystem::path db_path;  // the history's location, a URL's password masked
  // Issue 30: the pairs of R and L lenses of one job (qc/plant/pair.h FindPairs), judged; one
  // line each (and FindPairs's notes) for the index; their pair.json files (OUT/pairs/<R lens>+<L
  // lens>/pair.json), summary.json's "pairs" and OUT/pairs.csv.
  std::vector<PairResult> pairs;
  std::vector<std::string> pair_lines;
  std::filesystem::path pairs_csv;

  // 0 all pass, 1 some fail or indeterminate, 2 some could not be checked or were not run.
  int ExitCode() const;
};

// The history key's options: the resolved options of a lens as JSON (CheckOptionsJson without the
// paths, which are identified by their files' hashes, with the registration options) and its
// hash, SHA-256 of the lensqc version, a newline and that JSON.
std::string OptionsForHistory(const CheckOptions& options);
std::string OptionsHash(const std::string& lensqc_version, const std::string& options_json);

// Runs the batch. `progress` is called after every lens, one call at a time (from the worker
// that finished it). A lens that cannot be checked is a row with verdict error and its reason.
// Throws InvalidInputError for invalid options and for an output that would replace an input (a
// lens's file, the history, out_dir inside lens_folder, an input inside out_dir/lenses), before
// anything is written; IoError if the output folder or the history cannot be written (the batch
// stops; committed rows stay, so a rerun resumes).
BatchResult RunBatch(const std::vector<ManifestEntry>& lenses, const BatchOptions& options,
                     const ProgressCallback& progress = {});

// What RunBatch writes at its end, from `b.lenses` (their rows and folders) and `b.jobs`: the
// counts of `b` recomputed, the thumbnails, summary.csv, summary.json and index.html in
// options.out_dir (b's paths set). With per_lens_scale, a lens that has a thumbnail already
// (has_thumbnail) keeps it, so a station calling this after each lens draws only the new one.
// `title` heads the index (empty: "lensqc batch <OUT's name>"). Throws IoError.
void WriteBatchOutputs(BatchResult& b, const BatchOptions& options, const std::string& title = {});

}  // namespace lensqc::qc
