#include "qc/check/tessellation_cache.h"

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>

#include "core/atomic_file.h"
#include "core/cache_folder.h"
#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"
#include "qc/check/check.h"

namespace lensqc::qc {
namespace {

// Bump kFormatVersion when the file layout changes, kTessellatorVersion when
// FaceSurface::Tessellate (nurbs/face_surface.cc) would make a different mesh for the same
// surface and chord: both are part of every key, so old files are then simply not found.
constexpr uint32_t kFormatVersion = 1;
constexpr int kTessellatorVersion = 3;
constexpr char kMagic[] = "LENSQC-TESSELLATION\n";  // 20 bytes, without the terminating zero
constexpr size_t kMagicSize = sizeof(kMagic) - 1;
constexpr uint32_t kByteOrderMark = 0x01020304;  // read back in another order on a foreign host
constexpr size_t kDigestHexSize = 64;
// The memory level holds this many tessellations (a few designs' levels), the oldest dropped.
constexpr size_t kMemoryEntries = 12;

template <typename T>
void Put(std::string& out, const T& value) {
  out.append(reinterpret_cast<const char*>(&value), sizeof(T));
}

// Reads from the bytes in order; every read checks the remaining length.
class Reader {
 public:
  explicit Reader(std::string_view bytes) : bytes_(bytes) {}
  template <typename T>
  bool Get(T& value) {
    if (bytes_.size() - pos_ < sizeof(T)) return false;
    std::memcpy(&value, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool GetBytes(size_t n, std::string_view& out) {
    if (bytes_.size() - pos_ < n) return false;
    out = bytes_.substr(pos_, n);
    pos_ += n;
    return true;
  }
  size_t Remaining() const { return bytes_.size() - pos_; }

 private:
  std::string_view bytes_;
  size_t pos_ = 0;
};

struct MemoryCache {
  std::mutex mutex;
  std::map<std::string, std::shared_ptr<const Tessellation>> entries;
  std::deque<std::string> order;  // oldest first
};

MemoryCache& Memory() {
  static MemoryCache cache;
  return cache;
}

std::shared_ptr<const Tessellation> FromMemory(const std::string& key) {
  MemoryCache& m = Memory();
  const std::lock_guard<std::mutex> lock(m.mutex);
  const auto it = m.entries.find(key);
  return it == m.entries.end() ? nullptr : it->second;
}

void ToMemory(const std::string& key, std::shared_ptr<const Tessellation> t) {
  MemoryCache& m = Memory();
  const std::lock_guard<std::mutex> lock(m.mutex);
  if (m.entries.count(key)) return;
  m.entries.emplace(key, std::move(t));
  m.order.push_back(key);
  while (m.order.size() > kMemoryEntries) {
    m.entries.erase(m.order.front());
    m.order.pop_front();
  }
}

std::optional<std::string> ReadWholeFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return std::nullopt;
  std::ostringstream s;
  s << in.rdbuf();
  if (in.bad()) return std::nullopt;
  return std::move(s).str();
}

}  // namespace

std::string TessellationKey::Text() const {
  char chord[40];
  std::snprintf(chord, sizeof chord, "%.17g", chord_mm);
  return "lensqc tessellation format " + std::to_string(kFormatVersion) + " tessellator " +
         std::to_string(kTessellatorVersion) + " design sha256 " + design_sha256 + " face " +
         std::to_string(face_index) + " chord_mm " + chord;
}

std::string TessellationKey::FileName() const {
  // The key's own digest: a fixed-length name that changes with every part of the key.
  return design_sha256.substr(0, 16) + "-face" + std::to_string(face_index) + "-" +
         Sha256Hex(Text()).substr(0, 16) + ".tess";
}

std::string EncodeTessellation(const Tessellation& t, const TessellationKey& key) {
  const Mesh& m = t.mesh;
  std::string out(kMagic, kMagicSize);
  Put(out, kByteOrderMark);
  Put(out, kFormatVersion);
  const std::string text = key.Text();
  Put(out, static_cast<uint32_t>(text.size()));
  out += text;
  Put(out, t.requested_chord_mm);
  Put(out, t.achieved_chord_mm);
  Put(out, t.seconds);
  Put(out, static_cast<uint64_t>(m.vertices.size()));
  Put(out, static_cast<uint64_t>(m.triangles.size()));
  Put(out, static_cast<uint64_t>(m.normals.size()));
  for (const Vec3& v : m.vertices) Put(out, v.x()), Put(out, v.y()), Put(out, v.z());
  for (const auto& tri : m.triangles) Put(out, tri[0]), Put(out, tri[1]), Put(out, tri[2]);
  for (const Vec3& n : m.normals) Put(out, n.x()), Put(out, n.y()), Put(out, n.z());
  out += Sha256Hex(out);
  return out;
}

std::optional<Tessellation> DecodeTessellation(std::string_view bytes, const TessellationKey& key,
                                               std::string* why) {
  const auto fail = [&](const std::string& reason) -> std::optional<Tessellation> {
    if (why) *why = reason;
    return std::nullopt;
  };
  if (bytes.size() < kMagicSize + kDigestHexSize || bytes.substr(0, kMagicSize) != kMagic)
    return fail("not a lensqc tessellation file");
  const std::string_view body = bytes.substr(0, bytes.size() - kDigestHexSize);
  if (Sha256Hex(body) != bytes.substr(bytes.size() - kDigestHexSize))
    return fail("checksum mismatch (truncated or corrupt)");
  Reader r(body.substr(kMagicSize));
  uint32_t mark = 0, version = 0, key_size = 0;
  if (!r.Get(mark) || mark != kByteOrderMark) return fail("written on a host of another byte order");
  if (!r.Get(version) || version != kFormatVersion)
    return fail("format version " + std::to_string(version) + ", not " +
                std::to_string(kFormatVersion));
  std::string_view text;
  if (!r.Get(key_size) || !r.GetBytes(key_size, text)) return fail("truncated key");
  if (text != key.Text()) return fail("made for another key: " + std::string(text));
  Tessellation t;
  uint64_t nv = 0, nt = 0, nn = 0;
  if (!r.Get(t.requested_chord_mm) || !r.Get(t.achieved_chord_mm) || !r.Get(t.seconds) ||
      !r.Get(nv) || !r.Get(nt) || !r.Get(nn))
    return fail("truncated header");
  // The sizes must account for the rest exactly (before anything is allocated from them).
  if (nv > (1ull << 32) || nt > (1ull << 33) || (nn != 0 && nn != nv) ||
      r.Remaining() != nv * 24 + nt * 12 + nn * 24)
    return fail("sizes do not match the file's length");
  t.mesh.vertices.resize(nv);
  t.mesh.triangles.resize(nt);
  t.mesh.normals.resize(nn);
  for (Vec3& v : t.mesh.vertices) r.Get(v.x()), r.Get(v.y()), r.Get(v.z());
  for (auto& tri : t.mesh.triangles) r.Get(tri[0]), r.Get(tri[1]), r.Get(tri[2]);
  for (Vec3& n : t.mesh.normals) r.Get(n.x()), r.Get(n.y()), r.Get(n.z());
  if (t.requested_chord_mm != key.chord_mm || !(t.achieved_chord_mm >= 0))
    return fail("chord fields do not match the key");
  try {
    t.mesh.Validate("cached tessellation");
  } catch (const InvalidInputError& e) {
    return fail(e.what());
  }
  return t;
}

CachedTessellation CachedTessellate(const ExactSurface& surface, const TessellationKey& key,
                                    const std::filesystem::path& cache_dir) {
  const std::string text = key.Text();
  CachedTessellation out;
  if ((out.tessellation = FromMemory(text))) {
    out.source = TessellationSource::kMemory;
    return out;
  }
  const std::filesystem::path file = cache_dir.empty() ? cache_dir : cache_dir / key.FileName();
  if (!file.empty()) {
    const Timer timer;
    if (const std::optional<std::string> bytes = ReadWholeFile(file)) {
      std::string why;
      if (std::optional<Tessellation> t = DecodeTessellation(*bytes, key, &why)) {
        t->seconds = timer.Seconds();  // what it cost this time: the read
        out.tessellation = std::make_shared<const Tessellation>(std::move(*t));
        out.source = TessellationSource::kDisk;
        ToMemory(text, out.tessellation);
        MarkCacheFileUsed(file);
        LogDebug("tessellation cache: read ", file.string());
        return out;
      }
      out.note = file.string() + " ignored (" + why + "); made again";
      LogWarning("tessellation cache: ", out.note);
    }
  }
  out.tessellation = std::make_shared<const Tessellation>(surface.Tessellate(key.chord_mm));
  out.source = TessellationSource::kMade;
  ToMemory(text, out.tessellation);
  if (!file.empty() && out.tessellation->mesh.fields.empty()) {
    try {
      EnsureDirectory(cache_dir);
      WriteFileAtomically(file, EncodeTessellation(*out.tessellation, key));
      TrimCacheFolderNowAndThen(cache_dir);
    } catch (const IoError& e) {
      out.note = std::string("not written: ") + e.what();
      LogWarning("tessellation cache: ", out.note);
    }
  }
  return out;
}

std::filesystem::path DefaultTessellationCacheDir() {
  const char* xdg = std::getenv("XDG_CACHE_HOME");
  // The XDG base-directory rules: a relative XDG_CACHE_HOME is invalid and ignored.
  if (xdg && *xdg && std::filesystem::path(xdg).is_absolute())
    return std::filesystem::path(xdg) / "lensqc" / "tessellations";
  const char* home = std::getenv("HOME");
  if (home && *home) return std::filesystem::path(home) / ".cache" / "lensqc" / "tessellations";
  return {};
}

void ClearTessellationMemoryCache() {
  MemoryCache& m = Memory();
  const std::lock_guard<std::mutex> lock(m.mutex);
  m.entries.clear();
  m.order.clear();
}

}  // namespace lensqc::qc
