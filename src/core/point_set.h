// A measured point set: probe ball centres or scanner points, in millimetres, in the measuring
// machine's frame ("measurement" frame).
#pragma once

#include <string>
#include <vector>

#include "core/geometry.h"

namespace lensqc {

struct PointSet {
  std::vector<Vec3> points;       // mm, measurement frame
  std::vector<long> source_lines; // empty, or the 1-based line (or record) each point came from
  std::vector<Vec3> normals;      // empty, or one unit normal per point (estimated or given)
  std::string source_path;        // where the points were read from, for messages

  size_t size() const { return points.size(); }
  bool empty() const { return points.empty(); }
  Aabb Bounds() const {
    Aabb box;
    for (const Vec3& p : points) box.Extend(p);
    return box;
  }
};

}  // namespace lensqc
