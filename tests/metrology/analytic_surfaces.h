// Analytic surfaces with closed-form position, derivatives, curvature and foot points: the known
// answers of the metrology tests (and the bench). Header only, no GoogleTest, so that
// bench/metrology can use it too.
//
// Both are height fields z = f(x, y) over a round blank of radius `blank_radius_mm`, parameterised
// by (u, v) = (x, y), apex at the origin, convex seen from +z (the measured side).
#pragma once

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "core/errors.h"
#include "core/exact_surface.h"
#include "core/log.h"

namespace lensqc::testing {

class HeightFieldSurface : public ExactSurface {
 public:
  struct Height {
    double f = 0, fx = 0, fy = 0, fxx = 0, fxy = 0, fyy = 0;
  };

  explicit HeightFieldSurface(double blank_radius_mm) : radius_(blank_radius_mm) {}

  virtual Height At(double x, double y) const = 0;

  UvBox Domain() const override { return {Vec2(-radius_, -radius_), Vec2(radius_, radius_)}; }
  bool Contains(const Vec2& uv) const override { return uv.norm() <= radius_; }
  Aabb Bounds() const override {
    // Convex caps: highest at the apex, lowest on the rim.
    Aabb box;
    box.Extend(Vec3(0, 0, At(0, 0).f));
    for (int i = 0; i < 360; ++i) {
      const double t = i * M_PI / 180.0;
      const double x = radius_ * std::cos(t), y = radius_ * std::sin(t);
      box.Extend(Vec3(x, y, At(x, y).f));
    }
    return box;
  }

  SurfacePoint Evaluate(const Vec2& uv) const override {
    const Height h = At(uv.x(), uv.y());
    SurfacePoint p;
    p.uv = uv;
    p.position = Vec3(uv.x(), uv.y(), h.f);
    p.du = Vec3(1, 0, h.fx);
    p.dv = Vec3(0, 1, h.fy);
    p.duu = Vec3(0, 0, h.fxx);
    p.duv = Vec3(0, 0, h.fxy);
    p.dvv = Vec3(0, 0, h.fyy);
    p.normal = Vec3(-h.fx, -h.fy, 1.0).normalized();
    return p;
  }

  // From the fundamental forms; the second one with the lensqc sign (convex positive), i.e. the
  // negative of n . S_uv for the upward normal.
  SurfaceCurvature Curvature(const Vec2& uv) const override {
    const Height h = At(uv.x(), uv.y());
    const double w = std::sqrt(1.0 + h.fx * h.fx + h.fy * h.fy);
    const double E = 1 + h.fx * h.fx, F = h.fx * h.fy, G = 1 + h.fy * h.fy;
    const double L = -h.fxx / w, M = -h.fxy / w, N = -h.fyy / w;
    const double a = E * G - F * F, b = -(E * N + G * L - 2 * F * M), c = L * N - M * M;
    const double disc = std::max(0.0, b * b - 4 * a * c);
    SurfaceCurvature k;
    k.k1 = (-b + std::sqrt(disc)) / (2 * a);
    k.k2 = (-b - std::sqrt(disc)) / (2 * a);
    k.mean = 0.5 * (k.k1 + k.k2);
    k.gaussian = k.k1 * k.k2;
    const SurfacePoint p = Evaluate(uv);
    k.umbilic = k.k1 - k.k2 <= 1e-12;
    if (k.umbilic) {
      k.dir1 = p.du.normalized();
      k.dir2 = p.normal.cross(k.dir1).normalized();
      return k;
    }
    auto direction = [&](double kk) {
      // (II - k I)(s, t) = 0; use the better-conditioned row.
      double s = M - kk * F, t = -(L - kk * E);
      if (std::hypot(s, t) < 1e-14) s = N - kk * G, t = -(M - kk * F);
      return Vec3(s * p.du + t * p.dv).normalized();
    };
    k.dir1 = direction(k.k1);
    k.dir2 = p.normal.cross(k.dir1).normalized();  // orthogonal in the tangent plane
    return k;
  }

  Tessellation Tessellate(double chord_mm) const override {
    if (!(chord_mm > 0)) throw InvalidInputError("Tessellate: chord must be > 0");
    // Chord of a step h on curvature k: h^2 k / 8. Curvature is at most that of the apex's
    // stronger meridian for these caps (a sphere, a torus near its outer equator).
    const SurfaceCurvature apex = Curvature(Vec2::Zero());
    const double h = std::sqrt(8.0 * chord_mm / std::max(apex.k1, 1e-9)) * 0.7;
    const int m = static_cast<int>(std::ceil(radius_ / h));
    Tessellation t;
    t.requested_chord_mm = chord_mm;
    std::vector<int> id((2 * m + 1) * (2 * m + 1), -1);
    for (int j = -m; j <= m; ++j)
      for (int i = -m; i <= m; ++i) {
        const Vec2 uv(i * h, j * h);
        if (!Contains(uv)) continue;
        id[(j + m) * (2 * m + 1) + (i + m)] = static_cast<int>(t.mesh.vertices.size());
        const SurfacePoint p = Evaluate(uv);
        t.mesh.vertices.push_back(p.position);
        t.mesh.normals.push_back(p.normal);
      }
    auto at = [&](int i, int j) { return id[(j + m) * (2 * m + 1) + (i + m)]; };
    for (int j = -m; j < m; ++j)
      for (int i = -m; i < m; ++i) {
        const int a = at(i, j), b = at(i + 1, j), c = at(i + 1, j + 1), d = at(i, j + 1);
        if (a >= 0 && b >= 0 && c >= 0)
          t.mesh.triangles.push_back({uint32_t(a), uint32_t(b), uint32_t(c)});
        if (a >= 0 && c >= 0 && d >= 0)
          t.mesh.triangles.push_back({uint32_t(a), uint32_t(c), uint32_t(d)});
      }
    // Measured: vertical gap at each triangle's centroid (an upper bound of the normal distance).
    for (const auto& tri : t.mesh.triangles) {
      const Vec3 g =
          (t.mesh.vertices[tri[0]] + t.mesh.vertices[tri[1]] + t.mesh.vertices[tri[2]]) / 3.0;
      t.achieved_chord_mm = std::max(t.achieved_chord_mm, std::abs(At(g.x(), g.y()).f - g.z()));
    }
    return t;
  }

 protected:
  FootPoint MakeFoot(const Vec3& query, const Vec3& foot) const {
    FootPoint fp;
    fp.uv = foot.head<2>();
    fp.position = foot;
    fp.normal = Evaluate(fp.uv).normal;
    fp.signed_distance_mm = (query - foot).dot(fp.normal);
    fp.converged = true;
    fp.inside = fp.uv.norm() < radius_;
    return fp;
  }

  double radius_;
};

// Sphere of radius R, apex at the origin, centre at (0, 0, -R): curvature 1/R everywhere.
class SphereSurface : public HeightFieldSurface {
 public:
  SphereSurface(double radius_mm, double blank_radius_mm)
      : HeightFieldSurface(blank_radius_mm), r_(radius_mm) {}
  std::string Describe() const override { return Str("analytic sphere R = ", r_, " mm"); }
  Height At(double x, double y) const override {
    const double s = std::sqrt(r_ * r_ - x * x - y * y), s3 = s * s * s;
    return {s - r_, -x / s, -y / s, -(r_ * r_ - y * y) / s3, -x * y / s3, -(r_ * r_ - x * x) / s3};
  }
  FootPoint Project(const Vec3& query, const Vec2* = nullptr) const override {
    const Vec3 c(0, 0, -r_);
    return MakeFoot(query, c + r_ * (query - c).normalized());
  }
  double radius() const { return r_; }

 private:
  double r_;
};

// Toric cap: radius Rx in the x-z section, Ry in the y-z section (both through the apex). Exactly
// the outer part of the torus swept by the x-z circle of radius Rx (centre (0, 0, -Rx)) about
// the line through (0, 0, -Ry) parallel to x. Principal directions lie along x and y on the axes.
class ToricSurface : public HeightFieldSurface {
 public:
  ToricSurface(double rx_mm, double ry_mm, double blank_radius_mm)
      : HeightFieldSurface(blank_radius_mm), rx_(rx_mm), ry_(ry_mm) {}
  std::string Describe() const override {
    return Str("analytic toric Rx = ", rx_, " mm, Ry = ", ry_, " mm");
  }
  Height At(double x, double y) const override {
    const double g = std::sqrt(rx_ * rx_ - x * x);
    const double d = ry_ - rx_ + g, dp = -x / g, dpp = -rx_ * rx_ / (g * g * g);
    const double t = std::sqrt(d * d - y * y), t3 = t * t * t;
    Height h;
    h.f = t - ry_;
    h.fx = d * dp / t;
    h.fy = -y / t;
    h.fxx = (dp * dp + d * dpp) / t - (d * dp) * (d * dp) / t3;
    h.fxy = d * dp * y / t3;
    h.fyy = -d * d / t3;
    return h;
  }
  FootPoint Project(const Vec3& query, const Vec2* = nullptr) const override {
    // In the meridian half-plane (x, rho) about the sweep axis the surface is the circle of
    // radius Rx about (0, Ry - Rx).
    const double rho = std::hypot(query.y(), query.z() + ry_);
    const double phi = std::atan2(query.y(), query.z() + ry_);
    const Vec2 c(0.0, ry_ - rx_);
    const Vec2 f = c + rx_ * (Vec2(query.x(), rho) - c).normalized();
    return MakeFoot(query, Vec3(f.x(), f.y() * std::sin(phi), f.y() * std::cos(phi) - ry_));
  }

 private:
  double rx_, ry_;
};

}  // namespace lensqc::testing
