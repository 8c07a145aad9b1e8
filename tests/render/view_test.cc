#include "render/view.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/errors.h"
#include "test_util.h"

namespace lensqc::render {
namespace {

View PerspectiveLookingDown(double height_mm) {
  View view;
  view.projection = Projection::kPerspective;
  view.vertical_fov_deg = 40.0;
  view.width_px = 320;
  view.height_px = 200;
  view.near_mm = 5.0;
  view.far_mm = 200.0;
  view.view_from_world = Rigid3d(Eigen::Quaterniond::Identity(), Vec3(0, 0, -height_mm));
  return view;
}

View TiltedOrthographic() {
  View view;
  view.half_width_mm = 12.0;
  view.half_height_mm = 8.0;
  view.width_px = 240;
  view.height_px = 160;
  view.near_mm = 1.0;
  view.far_mm = 80.0;
  view.view_from_world = Rigid3d::FromAxisAngle(Vec3(1, 2, 0.5), 0.3, Vec3(1, -2, -40));
  return view;
}

TEST(View, ProjectAndUnprojectAreInverse) {
  auto rng = testing::Rng(7);
  std::uniform_real_distribution<double> px(-10, 330), depth(6, 150);
  for (const View& view : {PerspectiveLookingDown(60), TiltedOrthographic()}) {
    for (int i = 0; i < 200; ++i) {
      const Vec2 pixel(px(rng), 0.6 * px(rng));
      const double d = depth(rng);
      const Vec3 x = view.UnprojectDepth(pixel, d);
      EXPECT_LT((view.Project(x) - pixel).norm(), 1e-9);
      EXPECT_NEAR(view.EyeDepth(x), d, 1e-9);
    }
  }
}

TEST(View, PixelCentresAreAtIntegerCoordinates) {
  View view;  // orthographic, 2 x 2 px over +-1 mm, looking down -z from the origin
  view.half_width_mm = view.half_height_mm = 1.0;
  view.width_px = view.height_px = 2;
  // Pixel (0, 0) is the bottom-left one, its centre at view (-0.5, -0.5).
  EXPECT_LT((view.Project(Vec3(-0.5, -0.5, -3)) - Vec2(0, 0)).norm(), 1e-12);
  EXPECT_LT((view.Project(Vec3(0.5, 0.5, -3)) - Vec2(1, 1)).norm(), 1e-12);
  // The image's edges are at -0.5 and width - 0.5.
  EXPECT_LT((view.Project(Vec3(-1, 1, -3)) - Vec2(-0.5, 1.5)).norm(), 1e-12);
  EXPECT_DOUBLE_EQ(view.EyeDepth(Vec3(0.2, 0.1, -3)), 3.0);
}

TEST(View, ClipFromViewMatchesProjectAndDepthRange) {
  for (const View& view : {PerspectiveLookingDown(60), TiltedOrthographic()}) {
    const Vec3 x = view.UnprojectDepth(Vec2(17.3, 42.1), 30.0);
    const Eigen::Vector4d clip = view.ClipFromView() * (view.view_from_world * x).homogeneous();
    const Vec2 ndc = clip.head<2>() / clip.w();
    const Vec2 pixel(0.5 * (ndc.x() + 1) * view.width_px - 0.5,
                     0.5 * (ndc.y() + 1) * view.height_px - 0.5);
    EXPECT_LT((pixel - Vec2(17.3, 42.1)).norm(), 1e-9);
    for (auto [depth, ndc_z] : {std::pair{view.near_mm, -1.0}, std::pair{view.far_mm, 1.0}}) {
      const Eigen::Vector4d c = view.ClipFromView() * Eigen::Vector4d(0.1, 0.2, -depth, 1.0);
      EXPECT_NEAR(c.z() / c.w(), ndc_z, 1e-12);
    }
  }
}

TEST(View, PerspectiveProjectIsNanBehindTheCamera) {
  const View view = PerspectiveLookingDown(60);
  EXPECT_TRUE(view.Project(Vec3(0, 0, 70)).array().isNaN().all());
  EXPECT_TRUE(view.Project(Vec3(0, 0, 60)).array().isNaN().all());
}

TEST(View, OrthographicViewAlongFitsTheBox) {
  Aabb box;
  box.Extend(Vec3(-30, -20, -3));
  box.Extend(Vec3(40, 25, 9));
  for (const Vec3& direction : {Vec3(0, 0, -1), Vec3(0.3, -0.2, -1), Vec3(1, 0, 0)}) {
    const View view = OrthographicViewAlong(box, direction, 200, 2.0);
    EXPECT_NO_THROW(view.Validate());
    EXPECT_EQ(view.width_px, 200);
    EXPECT_EQ(view.height_px, 200);
    // The camera's -z axis is the direction.
    const Vec3 look = view.view_from_world.rotation.conjugate() * Vec3(0, 0, -1);
    EXPECT_LT((look - direction.normalized()).norm(), 1e-12);
    double min_depth = 1e9, max_depth = -1e9;
    for (int i = 0; i < 8; ++i) {
      const Vec3 c((i & 1) ? box.max.x() : box.min.x(), (i & 2) ? box.max.y() : box.min.y(),
                   (i & 4) ? box.max.z() : box.min.z());
      const Vec2 p = view.Project(c);
      // Inside the image with the margin (2 mm) to spare: at least 2 mm / pixel size pixels in.
      const double margin_px = 2.0 / (2 * view.half_width_mm / view.width_px);
      EXPECT_GE(p.x(), -0.5 + margin_px - 1e-9);
      EXPECT_LE(p.x(), view.width_px - 0.5 - margin_px + 1e-9);
      EXPECT_GE(p.y(), -0.5 + margin_px - 1e-9);
      EXPECT_LE(p.y(), view.height_px - 0.5 - margin_px + 1e-9);
      min_depth = std::min(min_depth, view.EyeDepth(c));
      max_depth = std::max(max_depth, view.EyeDepth(c));
    }
    EXPECT_NEAR(min_depth, view.near_mm + 2.0, 1e-9);
    EXPECT_NEAR(max_depth, view.far_mm - 2.0, 1e-9);
  }
  // Looking down -z: world x to the right, world y up.
  const View down = OrthographicViewAlong(box, Vec3(0, 0, -1), 100, 1.0);
  EXPECT_LT((down.view_from_world.rotation * Vec3::UnitX() - Vec3::UnitX()).norm(), 1e-12);
  EXPECT_LT((down.view_from_world.rotation * Vec3::UnitY() - Vec3::UnitY()).norm(), 1e-12);

  EXPECT_THROW(OrthographicViewAlong(Aabb(), Vec3(0, 0, -1), 100, 1.0), InvalidInputError);
  EXPECT_THROW(OrthographicViewAlong(box, Vec3::Zero(), 100, 1.0), InvalidInputError);
  EXPECT_THROW(OrthographicViewAlong(box, Vec3(0, 0, -1), 0, 1.0), InvalidInputError);
  EXPECT_THROW(OrthographicViewAlong(box, Vec3(0, 0, -1), 100, 0.0), InvalidInputError);
}

TEST(View, ValidateNamesTheField) {
  auto message = [](const View& v) {
    try {
      v.Validate();
    } catch (const InvalidInputError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  View v;
  EXPECT_EQ(message(v), "");
  v.near_mm = 0;
  EXPECT_NE(message(v).find("View.near_mm"), std::string::npos);
  v = View();
  v.far_mm = v.near_mm;
  EXPECT_NE(message(v).find("View.far_mm"), std::string::npos);
  v = View();
  v.width_px = 0;
  EXPECT_NE(message(v).find("View.width_px"), std::string::npos);
  v = View();
  v.half_height_mm = -1;
  EXPECT_NE(message(v).find("View.half_height_mm"), std::string::npos);
  v = View();
  v.projection = Projection::kPerspective;
  v.vertical_fov_deg = 180;
  EXPECT_NE(message(v).find("View.vertical_fov_deg"), std::string::npos);
}

DepthImage PlaneImage(int w, int h) {
  DepthImage image;
  image.width = w;
  image.height = h;
  for (int row = 0; row < h; ++row)
    for (int col = 0; col < w; ++col) image.depth_mm.push_back(10.0f + 0.5f * col - 0.25f * row);
  return image;
}

TEST(DepthImage, SampleBilinearIsExactForPlanesAndRefusesGaps) {
  DepthImage image = PlaneImage(5, 4);
  EXPECT_EQ(image.CoveredCount(), 20u);
  auto plane = [](double x, double y) { return 10.0 + 0.5 * x - 0.25 * y; };
  for (auto [x, y] : {std::pair{0.0, 0.0}, {1.3, 2.7}, {4.0, 3.0}, {3.99, 0.01}, {2.0, 1.5}}) {
    const auto d = image.SampleBilinear(x, y);
    ASSERT_TRUE(d.has_value()) << x << " " << y;
    EXPECT_NEAR(*d, plane(x, y), 1e-6);
  }
  // Between the outer pixel centres and the image edge there is only one pixel on that side.
  EXPECT_FALSE(image.SampleBilinear(-0.2, 1.0).has_value());
  EXPECT_FALSE(image.SampleBilinear(4.2, 1.0).has_value());
  EXPECT_FALSE(image.SampleBilinear(1.0, 3.5).has_value());
  EXPECT_FALSE(image.SampleBilinear(1e300, 1.0).has_value());
  EXPECT_FALSE(image.SampleBilinear(std::nan(""), 1.0).has_value());

  image.depth_mm[static_cast<size_t>(2) * 5 + 3] = std::nanf("");  // pixel (3, 2)
  EXPECT_FALSE(image.Covered(3, 2));
  EXPECT_EQ(image.CoveredCount(), 19u);
  EXPECT_FALSE(image.SampleBilinear(2.5, 1.5).has_value());
  EXPECT_FALSE(image.SampleBilinear(3.0, 2.0).has_value());
  EXPECT_TRUE(image.SampleBilinear(2.0, 2.0).has_value());  // weight of (3, 2) is zero
  EXPECT_TRUE(image.SampleBilinear(1.5, 1.5).has_value());
}

}  // namespace
}  // namespace lensqc::render
