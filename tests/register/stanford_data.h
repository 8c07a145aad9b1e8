// Reading the Stanford scanning repository's .conf files and perturbing poses, for the tests on
// the real scans in ../shared/data (LENSQC_SHARED_DATA).
#pragma once

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include "core/rigid3.h"

namespace lensqc::testing {

// Folder of the shared data sets, or empty when it is not there.
inline std::filesystem::path SharedDataDir() {
  const char* dir = std::getenv("LENSQC_SHARED_DATA");
  const std::filesystem::path p =
      dir ? std::filesystem::path(dir) : std::filesystem::path("../shared/data");
  return std::filesystem::is_directory(p) ? p : std::filesystem::path();
}

// `bmesh FILE tx ty tz qi qj qk qr` lines: common_from_scan with p_common = R(q)^T p + t (the
// transpose is Stanford's convention, verified on the data: see register_test.cc).
inline std::map<std::string, Rigid3d> ReadStanfordConf(const std::filesystem::path& path) {
  std::map<std::string, Rigid3d> poses;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream words(line);
    std::string key, file;
    double tx, ty, tz, qi, qj, qk, qr;
    if (!(words >> key >> file >> tx >> ty >> tz >> qi >> qj >> qk >> qr) || key != "bmesh")
      continue;
    const Eigen::Quaterniond q(qr, qi, qj, qk);
    poses[file] = Rigid3d(q.normalized().conjugate(), Vec3(tx, ty, tz));
  }
  return poses;
}

}  // namespace lensqc::testing
