// The QC history: every check of a batch as one row of an SQLite database (time, input files and
// their SHA-256, resolved options, figures, verdict, reason, output folder). A row is the proof
// that a lens's outputs are complete: the batch writes it only after them, in its own
// transaction, so an interrupted batch resumes with exactly the lenses that have no row.
//
// Rows are unique on (lens_id, design_sha256, measured_sha256, options_sha256): the same inputs
// checked again with the same options are recognised and skipped; a forced re-check replaces
// the row. SQLite types stay in history.cc.
#pragma once

#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/clock.h"  // UtcNowIso: the one time format of the history and the outputs
#include "qc/check.h"

namespace lensqc::qc {

// What identifies a check for skip detection.
struct HistoryKey {
  std::string lens_id;
  std::string design_sha256;    // empty when the file could not be read
  std::string measured_sha256;  // empty when the file could not be read
  std::string options_sha256;   // of HistoryRecord::options_json

  bool operator==(const HistoryKey&) const = default;
};

// One row.
struct HistoryRecord {
  HistoryKey key;
  std::string started_utc, finished_utc;  // ISO 8601, "2026-12-14T09:30:00Z"
  std::string design_path, measured_path;  // as given (absolute)
  std::string options_json;                // resolved options without the paths and lens id
  Verdict verdict = Verdict::kError;
  std::string reason;                      // why the verdict (or why the lens could not be checked)
  double rms_um = kUnset, pv_um = kUnset;  // deviation statistics; NaN for an error
  double min_um = kUnset, max_um = kUnset;  // deviation extremes (outliers excluded)
  double mean_sphere_p95_dpt = kUnset, cylinder_p95_dpt = kUnset;  // power deviation P95 |.|
  long points_read = 0, points_used = 0, outliers = 0;
  double check_seconds = 0;                // the check alone
  std::string output_dir;                  // the lens's output folder (absolute)
};

// A filled record for a check that ran (times are the caller's).
HistoryRecord MakeHistoryRecord(const CheckResult& result, const HistoryKey& key,
                                const std::string& options_json, const std::string& started_utc,
                                const std::string& finished_utc,
                                const std::filesystem::path& output_dir);

// An open history database. Thread-safe (one connection behind a mutex). Move-only.
class History {
 public:
  // Opens or creates the database (and its folder) in WAL mode and creates the table if needed.
  // Throws IoError naming the file (not a database, locked, not writable, newer schema).
  explicit History(const std::filesystem::path& path);
  ~History();
  History(History&&) noexcept;
  History& operator=(History&&) noexcept;
  History(const History&) = delete;
  History& operator=(const History&) = delete;

  // Inserts the row, replacing a row of the same key, in one transaction. Throws IoError.
  void Record(const HistoryRecord& record);
  // The row of `key`, if any. Throws IoError.
  std::optional<HistoryRecord> Find(const HistoryKey& key) const;
  // Number of rows. Throws IoError.
  size_t Count() const;
  // Every row in insertion order. Throws IoError.
  std::vector<HistoryRecord> All() const;
  const std::filesystem::path& Path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace lensqc::qc
