// lensqc's jet fit (metrology/jet_curvature.cc, over Eigen) against CGAL's Monge_via_jet_fitting,
// the implementation it follows: on the same patches (the k nearest points, the point itself
// first) of a tilted noisy sphero-cylinder, both give the same principal curvatures, directions
// and normal to rounding, for jets of degree 2 and 4. CGAL's header is included only here.
#include <CGAL/Monge_via_jet_fitting.h>
#include <CGAL/Simple_cartesian.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "metrology/jet_curvature.h"

namespace lensqc::metrology {
namespace {

using Kernel = CGAL::Simple_cartesian<double>;
using Fitting = CGAL::Monge_via_jet_fitting<Kernel>;

Vec3 ToVec(const Kernel::Vector_3& v) { return Vec3(v.x(), v.y(), v.z()); }

TEST(JetCurvatureAgainstCgal, SameCurvaturesDirectionsAndNormalsToRounding) {
  // z = x^2 / (2 * 80) + y^2 / (2 * 100) on a jittered 1 mm raster, 0.5 um noise, tilted 10 deg.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  std::normal_distribution<double> noise(0.0, 0.5e-3);
  const Eigen::Matrix3d tilt = Eigen::AngleAxisd(0.17, Vec3(1, 2, 0).normalized()).toRotationMatrix();
  std::vector<Vec3> points;
  for (int iy = -10; iy <= 10; ++iy)
    for (int ix = -10; ix <= 10; ++ix) {
      const double x = ix + jitter(rng), y = iy + jitter(rng);
      points.push_back(tilt * Vec3(x, y, x * x / 160.0 + y * y / 200.0 + noise(rng)));
    }
  const Vec3 towards = tilt * Vec3::UnitZ();
  for (int degree : {2, 4}) {
    JetOptions options;
    options.fitting_degree = degree;
    options.k = degree == 2 ? 25 : 40;
    options.towards = towards;
    const std::vector<uint32_t> at = {0, 17, 220, 221, 300, 440};
    std::vector<Vec3> normals;
    const std::vector<SurfaceCurvature> ours = JetCurvatureAt(points, at, options, &normals);
    for (size_t a = 0; a < at.size(); ++a) {
      const Vec3& p = points[at[a]];
      std::vector<Vec3> patch(points);
      std::sort(patch.begin(), patch.end(), [&](const Vec3& u, const Vec3& v) {
        return (u - p).squaredNorm() < (v - p).squaredNorm();
      });
      patch.resize(static_cast<size_t>(options.k));
      std::vector<Kernel::Point_3> cgal_patch;
      for (const Vec3& q : patch) cgal_patch.emplace_back(q.x(), q.y(), q.z());
      Fitting fitting;
      const Fitting::Monge_form monge =
          fitting(cgal_patch.begin(), cgal_patch.end(), static_cast<size_t>(degree), 2);
      Vec3 n = ToVec(monge.normal_direction());
      const double s = n.dot(towards) >= 0 ? 1.0 : -1.0;
      const double k1 = -s * monge.principal_curvatures(0), k2 = -s * monge.principal_curvatures(1);
      SCOPED_TRACE(::testing::Message() << "degree " << degree << ", point " << at[a]);
      EXPECT_NEAR(ours[a].k1, std::max(k1, k2), 1e-10);
      EXPECT_NEAR(ours[a].k2, std::min(k1, k2), 1e-10);
      // And both near the truth at the degree lensqc uses (a quartic over 40 noisy points at a
      // corner wanders): concave seen from `towards`, so negative (lensqc's sign).
      if (degree == 2) {
        EXPECT_NEAR(ours[a].k1, -1.0 / 100.0, 1e-3);
        EXPECT_NEAR(ours[a].k2, -1.0 / 80.0, 1e-3);
      }
      EXPECT_NEAR(std::abs(normals[a].dot(s * n.normalized())), 1.0, 1e-12);
      const Vec3 cgal_dir1 = ToVec(k1 >= k2 ? monge.maximal_principal_direction()
                                            : monge.minimal_principal_direction()).normalized();
      EXPECT_NEAR(std::abs(ours[a].dir1.dot(cgal_dir1)), 1.0, 1e-8);
    }
  }
}

}  // namespace
}  // namespace lensqc::metrology
