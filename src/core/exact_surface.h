// The exact (analytic) surface of a design, as the rest of lensqc sees it. nurbs/ implements it for
// OpenCASCADE faces; registration, metrology and reports consume it without knowing OCCT.
//
// Conventions (docs/frames.md):
// - Lengths in mm, in the design frame; the optical axis is +z and the lens is measured from +z.
// - normal() is the unit normal oriented to the measured side (n.z > 0 at the domain centre).
// - Curvature is positive where the surface is convex seen from the normal side, i.e. the centre of
//   curvature lies on the -normal side (a plus front surface has positive curvature), in 1/mm.
// - Implementations are immutable after construction; every const method is thread-safe.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "core/geometry.h"
#include "core/mesh.h"

namespace lensqc {

// The surface and its derivatives at one parameter (u, v).
struct SurfacePoint {
  Vec2 uv = Vec2::Zero();
  Vec3 position = Vec3::Zero();  // S(u, v), mm
  Vec3 normal = Vec3::UnitZ();   // unit, oriented to the measured side
  Vec3 du = Vec3::Zero(), dv = Vec3::Zero();                      // first derivatives
  Vec3 duu = Vec3::Zero(), duv = Vec3::Zero(), dvv = Vec3::Zero();  // second derivatives
};

// Curvature at one point, sign convention as above.
struct SurfaceCurvature {
  double k1 = 0.0;        // larger principal curvature, 1/mm
  double k2 = 0.0;        // smaller principal curvature, 1/mm
  double mean = 0.0;      // (k1 + k2) / 2, 1/mm
  double gaussian = 0.0;  // k1 * k2, 1/mm^2
  Vec3 dir1 = Vec3::UnitX();  // unit tangent direction of k1 (design frame)
  Vec3 dir2 = Vec3::UnitY();  // unit tangent direction of k2
  bool umbilic = false;   // k1 == k2 within 1e-12/mm: directions are arbitrary
};

// The foot point of a query point: the closest point of the (trimmed) surface.
struct FootPoint {
  Vec2 uv = Vec2::Zero();
  Vec3 position = Vec3::Zero();   // mm
  Vec3 normal = Vec3::UnitZ();    // oriented surface normal at the foot point
  double signed_distance_mm = 0;  // (query - position) . normal: positive on the measured side
  bool converged = false;         // Newton's orthogonality condition met
  bool inside = false;            // foot point lies inside the trimmed face (not on its boundary)
  int iterations = 0;
};

// A tessellation and the chord error it was measured to have.
struct Tessellation {
  Mesh mesh;                       // vertex normals filled, oriented to the measured side
  double requested_chord_mm = 0;   // the tolerance asked for
  double achieved_chord_mm = 0;    // largest measured distance of a triangle to the surface
  double seconds = 0;
};

class ExactSurface {
 public:
  virtual ~ExactSurface() = default;

  // Human-readable description for logs and reports ("B-spline 8x8 poles, degree 3x3, face 0").
  virtual std::string Describe() const = 0;
  // Parameter box of the underlying surface (the trimmed face lies within it).
  virtual UvBox Domain() const = 0;
  // True if (u, v) lies inside the face's trimming boundary.
  virtual bool Contains(const Vec2& uv) const = 0;
  // Bounding box of the trimmed face in the design frame.
  virtual Aabb Bounds() const = 0;

  virtual SurfacePoint Evaluate(const Vec2& uv) const = 0;
  virtual SurfaceCurvature Curvature(const Vec2& uv) const = 0;

  // Closest point to `query`. `seed`, if given, is a starting (u, v); otherwise one is searched.
  virtual FootPoint Project(const Vec3& query, const Vec2* seed = nullptr) const = 0;

  // Mesh whose every point is within `chord_mm` of the surface (measured, see Tessellation).
  virtual Tessellation Tessellate(double chord_mm) const = 0;

  // Foot points of many queries; parallel where the implementation can.
  virtual std::vector<FootPoint> ProjectAll(const std::vector<Vec3>& queries) const;
};

// A level-of-detail pyramid: tessellations from coarse to fine.
std::vector<Tessellation> TessellatePyramid(const ExactSurface& surface,
                                            const std::vector<double>& chords_mm);

}  // namespace lensqc
