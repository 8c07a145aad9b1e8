// The scan pairs of issue 7 (Stanford bunny and dragon), their ground truth from the .conf files,
// loading with levels of detail, perturbation and the error measures; shared by register_test and
// bench/register.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "core/mesh.h"
#include "core/rigid3.h"
#include "metrology/range_grid_ply.h"
#include "stanford_data.h"

namespace lensqc::testing {

struct ScanPair {
  std::string folder;  // under the shared data folder
  std::string conf;    // the .conf file in it
  std::string fixed;   // scan file names
  std::string moving;
  std::string label;
};

// GoogleTest prints a parameter by this (else as bytes).
inline void PrintTo(const ScanPair& p, std::ostream* os) { *os << p.label; }

inline std::vector<ScanPair> StanfordPairs() {
  const std::string b = "stanford_bunny_scans", d = "stanford_dragon_stand_scans";
  const std::string bc = "bun.conf", dc = "dragonStandRight.conf";
  return {
      {b, bc, "bun000.ply", "bun045.ply", "bun045->bun000"},
      {b, bc, "bun000.ply", "bun315.ply", "bun315->bun000"},
      {b, bc, "bun045.ply", "bun090.ply", "bun090->bun045"},
      {b, bc, "bun315.ply", "chin.ply", "chin->bun315"},
      {b, bc, "bun180.ply", "top2.ply", "top2->bun180"},
      {b, bc, "bun045.ply", "top3.ply", "top3->bun045"},
      {d, dc, "dragonStandRight_0.ply", "dragonStandRight_24.ply", "dragon24->0"},
      {d, dc, "dragonStandRight_0.ply", "dragonStandRight_336.ply", "dragon336->0"},
      {d, dc, "dragonStandRight_24.ply", "dragonStandRight_48.ply", "dragon48->24"},
  };
}

struct LoadedPair {
  Mesh fixed;                           // full resolution, fixed scan frame (metres)
  Mesh moving;                          // full resolution, moving scan frame
  Rigid3d truth;                        // fixed_from_moving from the conf file
  Vec3 moving_centroid = Vec3::Zero();  // of the moving scan's vertices, moving frame
};

inline Mesh LoadScan(const std::filesystem::path& path) {
  return metrology::ReadRangeGridPly(path);
}

inline LoadedPair LoadPair(const std::filesystem::path& data, const ScanPair& p) {
  LoadedPair lp;
  const std::filesystem::path dir = data / p.folder;
  const auto conf = ReadStanfordConf(dir / p.conf);
  lp.fixed = LoadScan(dir / p.fixed);
  lp.moving = LoadScan(dir / p.moving);
  lp.truth = conf.at(p.fixed).Inverse() * conf.at(p.moving);
  for (const Vec3& v : lp.moving.vertices) lp.moving_centroid += v;
  lp.moving_centroid /= double(lp.moving.vertices.size());
  return lp;
}

// The truth disturbed by a rotation of angle_deg about an oblique axis through the moving scan's
// centroid and a shift of `shift` (input unit) in an oblique direction.
inline Rigid3d Perturb(const Rigid3d& truth,
                       const Vec3& moving_centroid,
                       double angle_deg,
                       double shift) {
  const Vec3 c = truth * moving_centroid;
  const Eigen::Quaterniond q(
      Eigen::AngleAxisd(angle_deg * M_PI / 180, Vec3(0.3, -0.8, 0.5).normalized()));
  const Rigid3d about_c(q, c - q * c + shift * Vec3(0.6, 0.7, -0.4).normalized());
  return about_c * truth;
}

struct PoseError {
  double rotation_deg = 0;  // angle of estimate * truth^-1
  double displacement = 0;  // of the moving centroid, input unit
};

inline PoseError ErrorOf(const Rigid3d& estimate,
                         const Rigid3d& truth,
                         const Vec3& moving_centroid) {
  PoseError e;
  e.rotation_deg = RotationAngleRad(estimate * truth.Inverse()) * 180 / M_PI;
  e.displacement = (estimate * moving_centroid - truth * moving_centroid).norm();
  return e;
}

}  // namespace lensqc::testing
