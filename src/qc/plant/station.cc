#include "qc/plant/station.h"

#include <exception>
#include <optional>
#include <system_error>
#include <utility>

#include "core/atomic_file.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/text.h"
#include "core/timer.h"
#include "qc/check/check_output.h"
#include "render/render_session.h"

namespace lensqc::qc {
namespace {

namespace fs = std::filesystem;
}  // namespace

std::string HashOrEmpty(const std::filesystem::path& path) {
  try {
    return Sha256File(path);
  } catch (const IoError&) {
    return "";  // the check reports why the file cannot be read
  }
}

std::shared_ptr<const PreparedDesign> DesignCache::Get(const CheckOptions& options,
                                                       const std::string& sha) {
  if (sha.empty()) return nullptr;
  const std::string key = Str(fs::absolute(options.design_path).lexically_normal().string(), "|",
                              options.face ? *options.face : -1, "|", sha);
  std::promise<std::shared_ptr<const PreparedDesign>> promise;
  std::shared_future<std::shared_ptr<const PreparedDesign>> future;
  bool mine = false;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = cache_.find(key);
    if (it == cache_.end()) {
      future = promise.get_future().share();
      cache_.emplace(key, future);
      mine = true;
    } else {
      future = it->second;
    }
  }
  if (mine) {
    std::shared_ptr<const PreparedDesign> prepared;
    try {
      PreparedDesign p = PrepareDesign(options);
      if (p.sha256 == sha) prepared = std::make_shared<const PreparedDesign>(std::move(p));
      ++prepared_;
    } catch (const std::exception& e) {
      LogDebug("design ", options.design_path.string(), " not prepared: ", e.what());
    }
    promise.set_value(prepared);
  }
  return future.get();
}

std::unique_ptr<render::RenderSession> StationRenderSession(bool wanted) {
  if (!wanted) return nullptr;
  try {
    return std::make_unique<render::RenderSession>();
  } catch (const RenderError& e) {
    LogWarning("no depth renderer for the checks of this thread: ", e.what());
    return nullptr;
  }
}

render::DepthRenderer* RendererOf(const std::unique_ptr<render::RenderSession>& session) {
  return session ? &session->Renderer() : nullptr;
}

fs::path LensOutputFolder(const fs::path& out_dir, const std::string& lens_id) {
  const fs::path p = out_dir / "lenses" / lens_id;
  std::error_code ec;
  const fs::path c = fs::weakly_canonical(fs::absolute(p), ec);
  return ec ? fs::absolute(p).lexically_normal() : c;
}

void CheckLensIntoHistory(const CheckOptions& o, const LensCheckRules& rules, History& history,
                          DesignCache& designs, render::DepthRenderer* renderer,
                          BatchLensResult& out, LensTimes* times) {
  LensTimes t;
  Timer timer;
  auto lap = [&](double& field) {
    field = timer.Seconds();
    timer.Restart();
    if (times) *times = t;
  };
  const std::string options_json = OptionsForHistory(o);
  const HistoryKey key{o.lens_id, HashOrEmpty(o.design_path), HashOrEmpty(o.measured_path),
                       OptionsHash(rules.lensqc_version, options_json)};
  lap(t.hash_s);
  std::error_code ec;
  // Also for a lens skipped now: a run killed while writing the thumbnails leaves them there.
  RemoveStaleTemporaries(out.output_dir);
  if (!rules.force) {
    // Skipped when the folder holds an earlier check of this key: its latest row (only that
    // one describes the files there, so the summary and the index never link other outputs).
    std::optional<HistoryRecord> latest = history.LatestInFolder(out.output_dir.string());
    lap(t.lookup_s);
    if (latest && fs::exists(out.output_dir / "result.json", ec) &&
        latest->key.lens_id == key.lens_id && latest->key.design_sha256 == key.design_sha256 &&
        latest->key.measured_sha256 == key.measured_sha256 &&
        (latest->key.options_sha256 == key.options_sha256 || rules.reuse_older_results)) {
      out.older_result = latest->key.options_sha256 != key.options_sha256;
      out.record = std::move(*latest);
      out.status = LensStatus::kSkipped;
      out.outputs_current = true;
      return;
    }
  }
  const std::string started = UtcNowIso();
  const std::shared_ptr<const PreparedDesign> prepared = designs.Get(o, key.design_sha256);
  CheckResult r = RunCheck(o, prepared.get(), renderer);
  lap(t.check_s);
  try {
    // The thumbnail is the batch's: made again at the end for a lens with a deviation map.
    RemoveAtomically(out.output_dir / "thumb.png");
    WriteCheckOutputs(r, out.output_dir);
    out.outputs_current = true;
  } catch (const IoError& err) {
    // The lens is recorded as not checkable; its folder may be unusable, the caller goes on.
    // What it still holds is an earlier run's: not linked, removed where possible.
    r.verdict = Verdict::kError;
    r.reason = Str("outputs could not be written: ", err.what());
    for (const std::filesystem::path& p : CheckOutputPaths(out.output_dir)) try {
        RemoveAtomically(p);
      } catch (const IoError&) {
      }
  }
  lap(t.outputs_s);
  out.record = MakeHistoryRecord(r, key, options_json, started, UtcNowIso(), out.output_dir);
  out.record.lensqc_version = rules.lensqc_version;
  out.record.outputs_json = OutputFileHashes(out.output_dir);  // what `lensqc verify` compares
  out.record.row_id = history.Record(out.record);  // only now: the lens's files are complete
  lap(t.record_s);
  out.status = LensStatus::kChecked;
}

}  // namespace lensqc::qc
