// Closed-form lens surfaces implementing lensqc::ExactSurface: the known answers of the metrology,
// registration and qc tests and of the benches (header only, no GoogleTest). A sphere and a toric
// (a true torus) with closed-form foot points, a conic asphere and a freeform height field without
// any symmetry. All are height fields z = h(x, y) over a circular face, parametrised by
// (u, v) = (x, y), convex seen from +z with the apex at the origin and normal +z there.
#pragma once

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "core/exact_surface.h"
#include "core/log.h"
#include "core/rigid3.h"
#include "core/timer.h"

namespace lensqc::testing {

// Height h and its partial derivatives at (x, y).
struct HeightJet {
  double h = 0, hx = 0, hy = 0, hxx = 0, hxy = 0, hyy = 0;
};

class HeightFieldSurface : public ExactSurface {
 public:
  explicit HeightFieldSurface(double face_radius_mm) : radius_(face_radius_mm) {}

  virtual HeightJet Jet(double x, double y) const = 0;

  UvBox Domain() const override { return UvBox{Vec2(-radius_, -radius_), Vec2(radius_, radius_)}; }
  bool Contains(const Vec2& uv) const override { return uv.norm() <= radius_; }
  Aabb Bounds() const override {
    Aabb box;
    const int n = 64;
    for (int i = 0; i <= n; ++i)
      for (int j = 0; j <= n; ++j) {
        const Vec2 uv(-radius_ + 2 * radius_ * i / n, -radius_ + 2 * radius_ * j / n);
        if (Contains(uv)) box.Extend(Evaluate(uv).position);
      }
    for (int k = 0; k < 360; ++k) {  // the rim carries the lowest points
      const double a = k * M_PI / 180;
      box.Extend(Evaluate(Vec2(radius_ * std::cos(a), radius_ * std::sin(a))).position);
    }
    return box;
  }

  SurfacePoint Evaluate(const Vec2& uv) const override {
    const HeightJet j = Jet(uv.x(), uv.y());
    SurfacePoint s;
    s.uv = uv;
    s.position = Vec3(uv.x(), uv.y(), j.h);
    s.du = Vec3(1, 0, j.hx);
    s.dv = Vec3(0, 1, j.hy);
    s.duu = Vec3(0, 0, j.hxx);
    s.duv = Vec3(0, 0, j.hxy);
    s.dvv = Vec3(0, 0, j.hyy);
    s.normal = Vec3(-j.hx, -j.hy, 1).normalized();
    return s;
  }

  SurfaceCurvature Curvature(const Vec2& uv) const override {
    const SurfacePoint s = Evaluate(uv);
    // Shape operator from the fundamental forms; the sign makes a convex (seen from +z) surface
    // positive: II is taken with -normal.
    Eigen::Matrix2d first, second;
    first << s.du.dot(s.du), s.du.dot(s.dv), s.du.dot(s.dv), s.dv.dot(s.dv);
    second << -s.duu.dot(s.normal), -s.duv.dot(s.normal), -s.duv.dot(s.normal),
        -s.dvv.dot(s.normal);
    const Eigen::Matrix2d shape = first.inverse() * second;
    Eigen::EigenSolver<Eigen::Matrix2d> es(shape);
    double k[2] = {es.eigenvalues()[0].real(), es.eigenvalues()[1].real()};
    Eigen::Vector2d d[2] = {es.eigenvectors().col(0).real(), es.eigenvectors().col(1).real()};
    if (k[1] > k[0]) {
      std::swap(k[0], k[1]);
      std::swap(d[0], d[1]);
    }
    SurfaceCurvature c;
    c.k1 = k[0];
    c.k2 = k[1];
    c.mean = 0.5 * (k[0] + k[1]);
    c.gaussian = k[0] * k[1];
    c.umbilic = std::abs(k[0] - k[1]) < 1e-12;
    c.dir1 = (d[0].x() * s.du + d[0].y() * s.dv).normalized();
    c.dir2 = (d[1].x() * s.du + d[1].y() * s.dv).normalized();
    return c;
  }

  // Newton's method on the orthogonality conditions (S - q) . S_u = (S - q) . S_v = 0, seeded from
  // `seed` or from the vertical projection (x, y) of the query (excellent for a height field).
  FootPoint Project(const Vec3& query, const Vec2* seed = nullptr) const override {
    Vec2 uv = seed ? *seed : Vec2(query.x(), query.y());
    FootPoint f;
    for (int it = 0; it < 50; ++it) {
      const SurfacePoint s = Evaluate(uv);
      const Vec3 d = s.position - query;
      const Eigen::Vector2d g(d.dot(s.du), d.dot(s.dv));
      Eigen::Matrix2d h;
      h << s.du.dot(s.du) + d.dot(s.duu), s.du.dot(s.dv) + d.dot(s.duv),
          s.du.dot(s.dv) + d.dot(s.duv), s.dv.dot(s.dv) + d.dot(s.dvv);
      Eigen::Vector2d step = -h.ldlt().solve(g);
      if (!step.allFinite() || h.determinant() <= 0) step = -g / s.du.dot(s.du);  // gradient step
      const double len = step.norm();
      if (len > 5.0) step *= 5.0 / len;
      uv += step;
      f.iterations = it + 1;
      if (len < 1e-13 * (1 + uv.norm())) {
        f.converged = true;
        break;
      }
    }
    const SurfacePoint s = Evaluate(uv);
    f.uv = uv;
    f.position = s.position;
    f.normal = s.normal;
    f.signed_distance_mm = (query - s.position).dot(s.normal);
    // Orthogonality check independent of the step test.
    const Vec3 d = query - s.position;
    f.converged = f.converged || (std::abs(d.dot(s.du)) < 1e-11 && std::abs(d.dot(s.dv)) < 1e-11);
    f.inside = Contains(uv);
    return f;
  }

  // Regular grid in (x, y) with its spacing from the largest curvature: chord ~ h^2 k / 8 for the
  // triangle diagonal h*sqrt(2); the achieved chord is measured at triangle centroids and edges.
  Tessellation Tessellate(double chord_mm) const override {
    double kmax = 1e-6;
    for (int i = -4; i <= 4; ++i)
      for (int j = -4; j <= 4; ++j) {
        const Vec2 uv(radius_ * i / 4.0, radius_ * j / 4.0);
        if (!Contains(uv)) continue;
        const SurfaceCurvature c = Curvature(uv);
        kmax = std::max({kmax, std::abs(c.k1), std::abs(c.k2)});
      }
    // The estimate from the largest curvature is refined until the measured chord meets the
    // request.
    Timer timer;
    double diag = std::sqrt(8.0 * chord_mm / kmax);
    Tessellation t;
    for (int attempt = 0; attempt < 8; ++attempt) {
      t = TessellateGrid(diag / std::sqrt(2.0));
      t.requested_chord_mm = chord_mm;
      if (t.achieved_chord_mm <= chord_mm) break;
      diag *= 0.95 * std::sqrt(chord_mm / t.achieved_chord_mm);
    }
    t.seconds = timer.Seconds();
    return t;
  }

  double FaceRadiusMm() const { return radius_; }

 protected:
  // The foot point `foot` of `query`, known in closed form.
  FootPoint ExactFoot(const Vec3& query, const Vec3& foot) const {
    FootPoint f;
    f.uv = foot.head<2>();
    f.position = foot;
    f.normal = Evaluate(f.uv).normal;
    f.signed_distance_mm = (query - foot).dot(f.normal);
    f.converged = true;
    f.inside = Contains(f.uv);
    return f;
  }

 private:
  Tessellation TessellateGrid(double h) const {
    const int n = std::max(2, int(std::ceil(2 * radius_ / h)));
    const double step = 2 * radius_ / n;
    Tessellation t;
    std::vector<int> index((n + 1) * (n + 1), -1);
    auto inside_margin = [&](int i, int j) {
      return Vec2(-radius_ + i * step, -radius_ + j * step).norm() <= radius_ + 1.5 * step;
    };
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i <= n; ++i)
        if (inside_margin(i, j)) {
          index[j * (n + 1) + i] = int(t.mesh.vertices.size());
          const SurfacePoint s = Evaluate(Vec2(-radius_ + i * step, -radius_ + j * step));
          t.mesh.vertices.push_back(s.position);
          t.mesh.normals.push_back(s.normal);
        }
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const int a = index[j * (n + 1) + i], b = index[j * (n + 1) + i + 1];
        const int c = index[(j + 1) * (n + 1) + i], d = index[(j + 1) * (n + 1) + i + 1];
        if (a < 0 || b < 0 || c < 0 || d < 0) continue;
        t.mesh.triangles.push_back({uint32_t(a), uint32_t(b), uint32_t(d)});
        t.mesh.triangles.push_back({uint32_t(a), uint32_t(d), uint32_t(c)});
      }
    for (const auto& tri : t.mesh.triangles) {
      const Vec3 centroid =
          (t.mesh.vertices[tri[0]] + t.mesh.vertices[tri[1]] + t.mesh.vertices[tri[2]]) / 3.0;
      const Vec3 mid = 0.5 * (t.mesh.vertices[tri[0]] + t.mesh.vertices[tri[2]]);
      for (const Vec3& q : {centroid, mid})
        t.achieved_chord_mm = std::max(t.achieved_chord_mm, std::abs(q.z() - Jet(q.x(), q.y()).h));
    }
    return t;
  }

  double radius_;
};

// Sphere of radius R, apex at the origin, centre at (0, 0, -R).
class SphereSurface : public HeightFieldSurface {
 public:
  SphereSurface(double radius_mm, double face_radius_mm)
      : HeightFieldSurface(face_radius_mm), r_(radius_mm) {}
  std::string Describe() const override { return Str("sphere R ", r_, " mm"); }
  HeightJet Jet(double x, double y) const override {
    const double w = std::sqrt(r_ * r_ - x * x - y * y);
    const double w3 = w * w * w;
    return {-r_ + w, -x / w, -y / w, -(r_ * r_ - y * y) / w3, -x * y / w3, -(r_ * r_ - x * x) / w3};
  }
  FootPoint Project(const Vec3& query, const Vec2* = nullptr) const override {
    const Vec3 c(0, 0, -r_);
    return ExactFoot(query, c + r_ * (query - c).normalized());
  }
  double RadiusMm() const { return r_; }

 private:
  double r_;
};

// A torus with curvature 1/Rx along x and 1/Ry along y at the apex: the circle of radius Ry in the
// plane x = 0 centred at (0, 0, -Ry), swept about the axis parallel to y through (0, 0, -Rx).
class ToricSurface : public HeightFieldSurface {
 public:
  ToricSurface(double rx_mm, double ry_mm, double face_radius_mm)
      : HeightFieldSurface(face_radius_mm), rx_(rx_mm), ry_(ry_mm) {}
  std::string Describe() const override { return Str("toric Rx ", rx_, " mm, Ry ", ry_, " mm"); }
  HeightJet Jet(double x, double y) const override {
    const double s = std::sqrt(ry_ * ry_ - y * y);
    const double rho = rx_ - ry_ + s;
    const double rho_y = -y / s;
    const double rho_yy = -ry_ * ry_ / (s * s * s);
    const double w = std::sqrt(rho * rho - x * x);
    const double w3 = w * w * w;
    HeightJet j;
    j.h = -rx_ + w;
    j.hx = -x / w;
    j.hy = rho * rho_y / w;
    j.hxx = -rho * rho / w3;
    j.hxy = x * rho * rho_y / w3;
    j.hyy = (rho_y * rho_y + rho * rho_yy) / w - (rho * rho_y) * (rho * rho_y) / w3;
    return j;
  }
  FootPoint Project(const Vec3& query, const Vec2* = nullptr) const override {
    // In the meridian half-plane (y, rho) about the sweep axis the surface is the circle of
    // radius Ry about (0, Rx - Ry).
    const double rho = std::hypot(query.x(), query.z() + rx_);
    const double phi = std::atan2(query.x(), query.z() + rx_);
    const Vec2 c(0.0, rx_ - ry_);
    const Vec2 f = c + ry_ * (Vec2(query.y(), rho) - c).normalized();
    return ExactFoot(query, Vec3(f.y() * std::sin(phi), f.x(), f.y() * std::cos(phi) - rx_));
  }
  double RxMm() const { return rx_; }

 private:
  double rx_, ry_;
};

// Conic asphere z = -c r^2 / (1 + sqrt(1 - (1 + k) c^2 r^2)), c = 1/R, conic constant k.
class ConicAsphereSurface : public HeightFieldSurface {
 public:
  ConicAsphereSurface(double radius_mm, double conic, double face_radius_mm)
      : HeightFieldSurface(face_radius_mm), c_(1.0 / radius_mm), k_(conic) {}
  std::string Describe() const override { return Str("conic asphere R ", 1 / c_, " mm, k ", k_); }
  HeightJet Jet(double x, double y) const override {
    const double s = x * x + y * y;
    const double a = (1 + k_) * c_ * c_;
    const double q = std::sqrt(1 - a * s);
    const double g = -c_ * s / (1 + q);
    const double g1 = -c_ / (2 * q);
    const double g2 = -a * c_ / (4 * q * q * q);
    return {g,
            2 * x * g1,
            2 * y * g1,
            2 * g1 + 4 * x * x * g2,
            4 * x * y * g2,
            2 * g1 + 4 * y * y * g2};
  }

 private:
  double c_, k_;
};

// A PAL-like freeform without continuous symmetry: z = -r^2/(2R) + a x^3 + b x y^2.
class FreeformSurface : public HeightFieldSurface {
 public:
  FreeformSurface(double radius_mm, double a, double b, double face_radius_mm)
      : HeightFieldSurface(face_radius_mm), r_(radius_mm), a_(a), b_(b) {}
  std::string Describe() const override {
    return Str("freeform R ", r_, " mm, a ", a_, ", b ", b_);
  }
  HeightJet Jet(double x, double y) const override {
    return {-(x * x + y * y) / (2 * r_) + a_ * x * x * x + b_ * x * y * y,
            -x / r_ + 3 * a_ * x * x + b_ * y * y,
            -y / r_ + 2 * b_ * x * y,
            -1 / r_ + 6 * a_ * x,
            2 * b_ * y,
            -1 / r_ + 2 * b_ * x};
  }

 private:
  double r_, a_, b_;
};

// A synthetic measurement: design points on a `raster_mm` raster within a circle of
// `aperture_mm` diameter, displaced along the normal by Gaussian noise, mapped into the measurement
// frame by measurement_from_design.
inline std::vector<Vec3> SampleMeasurement(const ExactSurface& design,
                                           const Rigid3d& measurement_from_design,
                                           double noise_um,
                                           uint64_t seed,
                                           double aperture_mm = 60.0,
                                           double raster_mm = 1.0) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, noise_um * 1e-3);
  std::vector<Vec3> points;
  const int n = int(std::floor(0.5 * aperture_mm / raster_mm));
  for (int j = -n; j <= n; ++j)
    for (int i = -n; i <= n; ++i) {
      const Vec2 uv(i * raster_mm, j * raster_mm);
      if (uv.norm() > 0.5 * aperture_mm) continue;
      const SurfacePoint s = design.Evaluate(uv);
      points.push_back(measurement_from_design * (s.position + noise(rng) * s.normal));
    }
  return points;
}

// The standard fixtures: 66 mm faces, measured over 60 mm.
inline SphereSurface TestSphere() { return SphereSurface(88.0, 33.0); }
inline ToricSurface TestToric() { return ToricSurface(100.0, 80.0, 33.0); }
inline ConicAsphereSurface TestAsphere() { return ConicAsphereSurface(90.0, -0.6, 33.0); }
// About 2 D of change in surface power across the face (PAL-like): a = 2e-5/mm^2.
inline FreeformSurface TestFreeform() { return FreeformSurface(95.0, 2e-5, -3e-5, 33.0); }

}  // namespace lensqc::testing
