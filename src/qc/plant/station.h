// One lens checked into an output folder and the history: the per-lens work that `lensqc batch`
// does on each worker and `lensqc watch` does for each file that arrives, so that both follow one
// code path (the same skip rule, outputs, history row and its one transaction per lens).
//
// What lasts between lenses is kept warm: the designs already read, hashed and tessellated
// (DesignCache) and a thread's EGL context and depth renderer (StationRenderSession).
#pragma once

#include <atomic>
#include <filesystem>
#include <future>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "qc/plant/batch.h"
#include "qc/check/check.h"
#include "qc/plant/history.h"

namespace lensqc::render {
class RenderSession;
}

namespace lensqc::qc {

// Designs read and tessellated once per (path, face, SHA-256): the first lens that needs one
// prepares it while later ones wait for the same result. Thread-safe. A design file that changes
// has another SHA-256, so it is prepared again.
class DesignCache {
 public:
  // Null if the design cannot be prepared (the check then reports why) or `sha256` is empty.
  std::shared_ptr<const PreparedDesign> Get(const CheckOptions& options, const std::string& sha256);
  // Designs prepared so far (each distinct key once).
  size_t Prepared() const { return prepared_; }

 private:
  std::mutex mutex_;
  std::map<std::string, std::shared_future<std::shared_ptr<const PreparedDesign>>> cache_;
  std::atomic<size_t> prepared_{0};
};

// A thread's graphics: its own EGL context and depth renderer, made, used and destroyed on that
// thread. Null when `wanted` is false (no depth-buffer stage, or its images drawn on the CPU:
// WantsEglRenderer) or EGL gives none (then with a warning; the checks make their own attempt and
// record theirs).
std::unique_ptr<render::RenderSession> StationRenderSession(bool wanted);
// The session's renderer, or null for none (what CheckLensIntoHistory takes).
render::DepthRenderer* RendererOf(const std::unique_ptr<render::RenderSession>& session);

// How a lens already in the history is treated.
struct LensCheckRules {
  bool force = false;                // check again a lens whose folder holds this check
  bool reuse_older_results = false;  // skip on the lens id and files alone (BatchOptions)
  std::string lensqc_version = LENSQC_VERSION;  // goes into the history key
};

// The lens's output folder OUT/lenses/<lens_id>, canonical (the history finds a folder's latest
// check by this text). `lens_id` must have passed ValidateLensId.
std::filesystem::path LensOutputFolder(const std::filesystem::path& out_dir,
                                       const std::string& lens_id);

// Where one lens's time went, seconds (for the watch's latency figures).
struct LensTimes {
  double hash_s = 0;     // SHA-256 of both files
  double lookup_s = 0;   // the history's latest row of the folder
  double check_s = 0;    // RunCheck
  double outputs_s = 0;  // report.png, result.json, deviations.csv
  double record_s = 0;   // the history row's transaction
};

// Checks one lens (options resolved, lens_id set) into `out.output_dir` (set by the caller, from
// LensOutputFolder): skipped (kSkipped, the earlier row in `out.record`) when that folder holds
// the outputs of an earlier check with the same key unless rules.force; else checked with the
// cached design and `renderer`, the outputs written (a thumb.png of an earlier run removed), and
// then, only then, the row appended to `history` in its own transaction (kChecked). A lens that
// cannot be checked or whose outputs cannot be written is a row with verdict error and its
// reason. `times`, if given, gets where the time went. Throws IoError only when the history
// cannot be written.
void CheckLensIntoHistory(const CheckOptions& options, const LensCheckRules& rules,
                          History& history, DesignCache& designs,
                          render::DepthRenderer* renderer, BatchLensResult& out,
                          LensTimes* times = nullptr);

// A file's SHA-256 as lowercase hex, or "" where it cannot be read (the check then says why).
std::string HashOrEmpty(const std::filesystem::path& path);

}  // namespace lensqc::qc
