// Tessellations of a design kept between checks, so that a station's second lens of a design
// does not tessellate it again (the depth-buffer stage's 0.002 mm level of a progressive design
// is most of a check's time). Two levels: this process's memory (a batch, a watcher, a bench)
// and a folder on disk (one `lensqc check` process per lens). A tessellation is keyed by the
// design file's SHA-256, the face used and the chord asked for, so an edited design file or
// another face never meets an old mesh.
//
// A disk file is never trusted: it carries a format version, its key and a SHA-256 of its
// contents, and its mesh is validated; a file that fails any of this (truncated, corrupt, from
// another lensqc, for another design) is ignored, the tessellation made again and the file
// rewritten. Files are written atomically, so two processes filling the cache at once are safe.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "core/exact_surface.h"

namespace lensqc::qc {

// Which tessellation.
struct TessellationKey {
  std::string design_sha256;  // of the design file (64 hex digits)
  int face_index = 0;         // 0-based face of the file the surface is
  double chord_mm = 0;        // chord asked of ExactSurface::Tessellate (> 0)

  // The key as text: also names the file format and tessellator versions, so a lensqc whose
  // tessellator changed never reads an older mesh as its own.
  std::string Text() const;
  // The cache file's name for this key (no folder).
  std::string FileName() const;
};

// Where a tessellation came from.
enum class TessellationSource { kMemory, kDisk, kMade };

struct CachedTessellation {
  std::shared_ptr<const Tessellation> tessellation;
  TessellationSource source = TessellationSource::kMade;
  // Why a disk file was not used, or could not be written ("" when all went well): for logs.
  std::string note;
};

// surface's tessellation for `key` (which must describe `surface`): from memory, else from
// `cache_dir` (when not empty), else made now; a made one is kept in memory and written to
// `cache_dir`. A cache folder that cannot be created or written is a warning, never an error:
// the check goes on without it. Thread-safe. Throws what surface.Tessellate throws.
CachedTessellation CachedTessellate(const ExactSurface& surface, const TessellationKey& key,
                                    const std::filesystem::path& cache_dir);

// The default folder: $XDG_CACHE_HOME/lensqc/tessellations, else
// $HOME/.cache/lensqc/tessellations; empty (no disk cache) when neither variable is set.
std::filesystem::path DefaultTessellationCacheDir();

// Empties this process's memory cache (tests: to see the disk level at work).
void ClearTessellationMemoryCache();

// The cache file's bytes, and the tessellation read back from them when they are a valid file
// for `key` (else nullopt, with the reason in *why). Exposed for the tests.
std::string EncodeTessellation(const Tessellation& t, const TessellationKey& key);
std::optional<Tessellation> DecodeTessellation(std::string_view bytes, const TessellationKey& key,
                                               std::string* why);

}  // namespace lensqc::qc
