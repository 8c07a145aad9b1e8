// Helpers shared by the test suites: tolerance matchers for domain types, fixed-seed generators,
// scratch folders.
#pragma once

#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <vector>

#include "core/rigid3.h"

namespace lensqc::testing {

// A whole text file ("" if it cannot be read: the caller's expectation then fails).
inline std::string ReadText(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// How many times `part` occurs in `text`, overlapping occurrences counted.
inline size_t Occurrences(const std::string& text, const std::string& part) {
  size_t n = 0;
  for (size_t at = text.find(part); at != std::string::npos; at = text.find(part, at + 1)) ++n;
  return n;
}

// Every test that draws random numbers uses this generator with its own fixed seed.
inline std::mt19937_64 Rng(uint64_t seed = 42) { return std::mt19937_64(seed); }

// This process's scratch folder: every file a test writes lies under it, one folder per process
// (CTest runs each test as its own process, in parallel). The shared main (test_main.cc) removes
// it when every test passed, and keeps it and says where when one failed; LENSQC_TEST_KEEP set
// keeps it always. A suite's runs thus leave nothing behind in the temporary folder.
inline const std::filesystem::path& ScratchRoot() {
  // The process id and the start's nanoseconds: containers sharing a temporary folder may run
  // processes of the same id.
  static const std::filesystem::path root =
      std::filesystem::temp_directory_path() / "lensqc-tests" /
      ("run-" + std::to_string(::getpid()) + "-" +
       std::to_string(std::chrono::steady_clock::now().time_since_epoch().count() % 1000000007));
  return root;
}

// A fresh, empty scratch folder `name` under ScratchRoot().
inline std::filesystem::path ScratchDir(const std::string& name) {
  const std::filesystem::path dir = ScratchRoot() / name;
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

// A fresh, empty scratch folder for the running test, named after it.
inline std::filesystem::path ScratchDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return ScratchDir(std::string(info->test_suite_name()) + "." + info->name());
}

// Root of the source tree (samples/ lives there).
inline std::filesystem::path SourceDir() {
  const char* dir = std::getenv("LENSQC_SOURCE_DIR");
  return dir ? std::filesystem::path(dir) : std::filesystem::current_path();
}

// A square raster of `step` mm clipped to a disk of `radius_mm` about the origin, as a tactile
// machine measures a lens: the default, 1 mm over a 60 mm aperture, has 2 821 points.
inline std::vector<Vec2> DiskRaster(double step = 1.0, double radius_mm = 30.0) {
  std::vector<Vec2> p;
  const int n = static_cast<int>(std::floor(radius_mm / step));
  for (int i = -n; i <= n; ++i)
    for (int j = -n; j <= n; ++j)
      if (std::hypot(i * step, j * step) <= radius_mm) p.emplace_back(i * step, j * step);
  return p;
}

// Byte c of pixel (x, y) of a test image in which neighbouring pixels and channels all differ.
inline uint8_t PatternByte(int x, int y, int c) {
  return static_cast<uint8_t>((x * 7 + y * 13 + c * 101) % 256);
}

// Poses compared in physical units; the tolerances appear in the failure message.
inline ::testing::AssertionResult PosesNear(const Rigid3d& a, const Rigid3d& b, double tol_um,
                                            double tol_urad) {
  const double dt_um = (a.translation - b.translation).norm() * 1e3;
  const double dr_urad = RotationAngleRad(a.Inverse() * b) * 1e6;
  if (dt_um <= tol_um && dr_urad <= tol_urad) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "poses differ by " << dt_um << " um (tolerance " << tol_um
                                       << ") and " << dr_urad << " urad (tolerance " << tol_urad
                                       << ")";
}

}  // namespace lensqc::testing
