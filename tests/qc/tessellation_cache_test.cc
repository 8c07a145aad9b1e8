// The tessellation cache: a mesh comes back bit for bit from memory and from disk; a disk file
// that is corrupt, truncated, foreign or for another key is ignored and rewritten, never used; a
// cache folder that cannot be written costs nothing but a note; and a check against a design
// whose levels come from the cache gives exactly the result of one that tessellated them.
#include "qc/check/tessellation_cache.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <sstream>

#include "common/analytic_surfaces.h"
#include "core/cache_folder.h"
#include "qc/check/check.h"
#include "test_util.h"

namespace lensqc::qc {
namespace {
namespace fs = std::filesystem;

// A sphere that counts its tessellations.
class CountingSphere : public testing::SphereSurface {
 public:
  CountingSphere() : SphereSurface(88.0, 33.0) {}
  Tessellation Tessellate(double chord_mm) const override {
    ++calls;
    return SphereSurface::Tessellate(chord_mm);
  }
  mutable std::atomic<int> calls{0};
};

// A key no other test (or run) uses: the process id in the "design hash".
TessellationKey UniqueKey(const std::string& tag, double chord_mm = 0.01) {
  return {Sha256Hex(tag + std::to_string(::getpid())), 0, chord_mm};
}

void ExpectSameMesh(const Tessellation& a, const Tessellation& b) {
  ASSERT_EQ(a.mesh.vertices.size(), b.mesh.vertices.size());
  ASSERT_EQ(a.mesh.triangles, b.mesh.triangles);
  ASSERT_EQ(a.mesh.normals.size(), b.mesh.normals.size());
  for (size_t i = 0; i < a.mesh.vertices.size(); ++i) {
    ASSERT_EQ(a.mesh.vertices[i], b.mesh.vertices[i]) << i;  // bit for bit, not nearly
    ASSERT_EQ(a.mesh.normals[i], b.mesh.normals[i]) << i;
  }
  EXPECT_EQ(a.requested_chord_mm, b.requested_chord_mm);
  EXPECT_EQ(a.achieved_chord_mm, b.achieved_chord_mm);
}

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void WriteBytes(const fs::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary | std::ios::trunc) << bytes;
}

TEST(TessellationCache, EncodedFileDecodesExactlyAndOnlyForItsKey) {
  const CountingSphere sphere;
  const TessellationKey key = UniqueKey("encode");
  const Tessellation t = sphere.Tessellate(key.chord_mm);
  ASSERT_GT(t.mesh.NumTriangles(), 100u);
  const std::string bytes = EncodeTessellation(t, key);
  std::string why;
  const std::optional<Tessellation> back = DecodeTessellation(bytes, key, &why);
  ASSERT_TRUE(back) << why;
  ExpectSameMesh(t, *back);

  TessellationKey other = key;
  other.face_index = 1;
  EXPECT_FALSE(DecodeTessellation(bytes, other, &why));
  EXPECT_NE(why.find("another key"), std::string::npos) << why;
  other = key;
  other.chord_mm = 0.02;
  EXPECT_FALSE(DecodeTessellation(bytes, other, &why));
  other = key;
  other.design_sha256 = Sha256Hex("another design");
  EXPECT_FALSE(DecodeTessellation(bytes, other, &why));

  std::string flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x10;  // one bit of one vertex
  EXPECT_FALSE(DecodeTessellation(flipped, key, &why));
  EXPECT_NE(why.find("checksum"), std::string::npos) << why;
  EXPECT_FALSE(DecodeTessellation(bytes.substr(0, bytes.size() - 1), key, &why));
  EXPECT_FALSE(DecodeTessellation(bytes.substr(0, 30), key, &why));
  EXPECT_FALSE(DecodeTessellation("", key, &why));
  EXPECT_FALSE(DecodeTessellation(std::string(200, 'x'), key, &why));
  EXPECT_NE(why.find("not a lensqc tessellation"), std::string::npos) << why;
}

TEST(TessellationCache, MemoryThenDiskThenMemoryWithoutTessellatingAgain) {
  const fs::path dir = testing::ScratchDir() / "cache";
  const CountingSphere sphere;
  const TessellationKey key = UniqueKey("levels");
  const CachedTessellation made = CachedTessellate(sphere, key, dir);
  EXPECT_EQ(made.source, TessellationSource::kMade);
  EXPECT_EQ(made.note, "");
  EXPECT_EQ(sphere.calls, 1);
  EXPECT_TRUE(fs::exists(dir / key.FileName()));
  EXPECT_TRUE(IsCacheFileName(key.FileName()));  // the folder's trim knows the name (cache_folder.h)

  EXPECT_EQ(CachedTessellate(sphere, key, dir).source, TessellationSource::kMemory);
  ClearTessellationMemoryCache();
  // A file read is marked used, so that the folder's trim (core/cache_folder.h) keeps it.
  const auto long_ago = fs::file_time_type::clock::now() - std::chrono::hours(24);
  fs::last_write_time(dir / key.FileName(), long_ago);
  const CachedTessellation read = CachedTessellate(sphere, key, dir);
  EXPECT_EQ(read.source, TessellationSource::kDisk);
  EXPECT_GT(fs::last_write_time(dir / key.FileName()), long_ago + std::chrono::hours(23));
  ExpectSameMesh(*made.tessellation, *read.tessellation);
  EXPECT_EQ(CachedTessellate(sphere, key, dir).source, TessellationSource::kMemory);
  EXPECT_EQ(sphere.calls, 1);

  // Without a folder the memory level still works; another chord is another tessellation.
  EXPECT_EQ(CachedTessellate(sphere, key, {}).source, TessellationSource::kMemory);
  EXPECT_EQ(CachedTessellate(sphere, UniqueKey("levels", 0.02), {}).source,
            TessellationSource::kMade);
  EXPECT_EQ(sphere.calls, 2);
}

TEST(TessellationCache, CorruptOrForeignFilesAreIgnoredAndRewritten) {
  const fs::path dir = testing::ScratchDir() / "cache";
  const CountingSphere sphere;
  const TessellationKey key = UniqueKey("corrupt");
  const CachedTessellation made = CachedTessellate(sphere, key, dir);
  const fs::path file = dir / key.FileName();
  const std::string good = ReadBytes(file);

  std::string flipped = good;
  flipped[good.size() / 3] ^= 0x01;
  const std::vector<std::string> bad = {flipped, good.substr(0, good.size() / 2), "garbage\n",
                                        std::string()};
  int expected_calls = 1;
  for (const std::string& b : bad) {
    WriteBytes(file, b);
    ClearTessellationMemoryCache();
    const CachedTessellation again = CachedTessellate(sphere, key, dir);
    EXPECT_EQ(again.source, TessellationSource::kMade);
    EXPECT_NE(again.note.find("ignored"), std::string::npos) << again.note;
    EXPECT_EQ(sphere.calls, ++expected_calls);
    ExpectSameMesh(*made.tessellation, *again.tessellation);
    // Rewritten whole: a valid file for the key again.
    std::string why;
    const std::optional<Tessellation> rewritten = DecodeTessellation(ReadBytes(file), key, &why);
    ASSERT_TRUE(rewritten) << why;
    ExpectSameMesh(*made.tessellation, *rewritten);
  }
  // A valid file of another key under this key's name is not this key's mesh.
  const TessellationKey other = UniqueKey("corrupt", 0.05);
  WriteBytes(file, EncodeTessellation(sphere.Tessellate(other.chord_mm), other));
  ++expected_calls;
  ClearTessellationMemoryCache();
  const CachedTessellation again = CachedTessellate(sphere, key, dir);
  EXPECT_EQ(again.source, TessellationSource::kMade);
  ExpectSameMesh(*made.tessellation, *again.tessellation);
}

TEST(TessellationCache, AFolderThatCannotBeWrittenIsANoteNotAnError) {
  const fs::path base = testing::ScratchDir();
  WriteBytes(base / "a-file", "x");
  const CountingSphere sphere;
  const TessellationKey key = UniqueKey("unwritable");
  const CachedTessellation c = CachedTessellate(sphere, key, base / "a-file" / "cache");
  EXPECT_EQ(c.source, TessellationSource::kMade);
  ASSERT_TRUE(c.tessellation);
  EXPECT_NE(c.note.find("not written"), std::string::npos) << c.note;
}

TEST(TessellationCache, DefaultFolderFollowsXdgCacheHomeThenHome) {
  const char* xdg = std::getenv("XDG_CACHE_HOME");
  const char* home = std::getenv("HOME");
  const std::string saved_xdg = xdg ? xdg : "", saved_home = home ? home : "";
  ::setenv("XDG_CACHE_HOME", "/var/cache/station", 1);
  EXPECT_EQ(DefaultTessellationCacheDir(), fs::path("/var/cache/station/lensqc/tessellations"));
  ::setenv("XDG_CACHE_HOME", "relative/ignored", 1);
  ::setenv("HOME", "/home/op", 1);
  EXPECT_EQ(DefaultTessellationCacheDir(), fs::path("/home/op/.cache/lensqc/tessellations"));
  ::unsetenv("XDG_CACHE_HOME");
  ::unsetenv("HOME");
  EXPECT_EQ(DefaultTessellationCacheDir(), fs::path());
  if (xdg) ::setenv("XDG_CACHE_HOME", saved_xdg.c_str(), 1);
  if (home) ::setenv("HOME", saved_home.c_str(), 1);
}

// The committed PAL sample checked three times: tessellating, with levels from the disk cache
// (memory cleared, as in a station's next process) and from memory. The results are identical
// to the last bit: the cache changes where the mesh comes from, nothing else.
TEST(TessellationCache, ACheckFromCachedLevelsEqualsOneThatTessellated) {
  const fs::path dir = testing::ScratchDir();
  CheckOptions o;
  o.design_path = testing::SourceDir() / "samples" / "pal" / "design.step";
  o.measured_path = testing::SourceDir() / "samples" / "pal" / "measured.xyz";
  o.probe_radius_mm = 1.0;
  o.refractive_index = 1.53;
  ClearTessellationMemoryCache();
  const CheckResult cold = RunCheck(o);  // no folder: tessellated here
  ASSERT_NE(cold.verdict, Verdict::kError) << cold.reason;
  o.tessellation_cache_dir = dir / "cache";
  ClearTessellationMemoryCache();
  const CheckResult writes = RunCheck(o);  // tessellates and writes the files
  ClearTessellationMemoryCache();
  const CheckResult from_disk = RunCheck(o);
  const CheckResult from_memory = RunCheck(o);
  // The levels the checks ran are cached, and only those: on pal the finest alone (the guess's
  // pose is closer than the coarse levels' chords, registration/depth_registration.h).
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir / "cache")) files += e.path().extension() == ".tess";
  int ran = 0;
  for (int evaluations : cold.registration.stages.at(1).evaluations_per_level) ran += evaluations > 0;
  EXPECT_EQ(ran, 1);
  EXPECT_EQ(files, ran);
  for (const CheckResult* r : {&writes, &from_disk, &from_memory}) {
    EXPECT_EQ(r->verdict, cold.verdict);
    EXPECT_EQ(r->registration.design_from_measurement.rotation.coeffs(),
              cold.registration.design_from_measurement.rotation.coeffs());
    EXPECT_EQ(r->registration.design_from_measurement.translation,
              cold.registration.design_from_measurement.translation);
    ASSERT_EQ(r->field.deviation_um.size(), cold.field.deviation_um.size());
    for (size_t i = 0; i < cold.field.deviation_um.size(); ++i)
      if (std::isfinite(cold.field.deviation_um[i])) {
        ASSERT_EQ(r->field.deviation_um[i], cold.field.deviation_um[i]) << i;
      }
    EXPECT_EQ(r->deviation.rms_um, cold.deviation.rms_um);
    EXPECT_EQ(r->deviation.pv_um, cold.deviation.pv_um);
  }
}

}  // namespace
}  // namespace lensqc::qc
