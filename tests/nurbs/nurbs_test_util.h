// Helpers of the nurbs tests: the four sample designs and a few checks.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "nurbs/sample_designs.h"

namespace lensqc::nurbs::testing {

struct NamedSpec {
  std::string name;
  SampleDesignSpec spec;
};

inline std::vector<NamedSpec> AllSampleSpecs() {
  std::vector<NamedSpec> out(4);
  out[0].name = "sphere";
  out[1].name = "toric";
  out[1].spec.kind = SampleDesignKind::kToric;
  out[1].spec.axis_deg = 25.0;
  out[2].name = "asphere";
  out[2].spec.kind = SampleDesignKind::kAsphere;
  out[2].spec.radius_mm = 90.0;
  out[2].spec.conic_constant = -0.6;
  out[3].name = "progressive";
  out[3].spec.kind = SampleDesignKind::kProgressive;
  return out;
}

// A (u, v) grid over the domain, n x n, including the box edges.
inline std::vector<Vec2> UvGrid(const UvBox& box, int n) {
  std::vector<Vec2> out;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i)
      out.push_back(box.min + Vec2((box.max - box.min).x() * i / (n - 1),
                                   (box.max - box.min).y() * j / (n - 1)));
  return out;
}

}  // namespace lensqc::nurbs::testing
