#include "render/depth_renderer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>
#include <thread>

#include "core/errors.h"
#include "render/egl_context.h"
#include "test_util.h"
#include "render/test_meshes.h"

namespace lensqc::render {
namespace {

class DepthRendererTest : public ::testing::Test {
 protected:
  static EglContextOptions Surfaceless() {
    EglContextOptions options;
    options.platform = EglPlatform::kSurfaceless;  // what CI has; the device platform is optional
    return options;
  }
  EglContext context_{Surfaceless()};
  DepthRenderer renderer_{context_};
};

TEST_F(DepthRendererTest, FlatPlaneHasConstantDepthInBothProjections) {
  const MeshHandle plane = renderer_.Upload(Square(-100, 100, -100, 100, 2.0));
  Aabb box;
  box.Extend(Vec3(-10, -10, -1));
  box.Extend(Vec3(10, 10, 3));
  const View ortho = OrthographicViewAlong(box, Vec3(0, 0, -1), 128, 1.0);
  View persp = PerspectiveAbove(50.0, 128, 30.0);
  persp.view_from_world = Rigid3d(Eigen::Quaterniond::Identity(), Vec3(0, 0, -50));
  for (const View& view : {ortho, persp}) {
    const DepthImage image = renderer_.Render(plane, Rigid3d(), view);
    ASSERT_EQ(image.width, 128);
    ASSERT_EQ(image.height, 128);
    EXPECT_EQ(image.CoveredCount(), 128u * 128u);
    const double expected = view.EyeDepth(Vec3(0, 0, 2.0));
    double worst = 0;
    for (float d : image.depth_mm) worst = std::max(worst, std::abs(d - expected));
    EXPECT_LT(worst, 1e-5) << "projection " << static_cast<int>(view.projection);
  }
}

TEST_F(DepthRendererTest, TiltedPlaneMatchesAnalyticEyeDepth) {
  const MeshHandle plane = renderer_.Upload(TiltedPlaneMesh());
  for (const View& view : TiltedPlaneViews()) {
    const DepthImage image = renderer_.Render(plane, Rigid3d(), view);
    EXPECT_EQ(image.CoveredCount(), 96u * 96u);
    EXPECT_LT(WorstTiltedPlaneDepthError(image, view), 1e-4)
        << "projection " << static_cast<int>(view.projection);
  }
}

// The grid's planar triangles lie inside the sphere: rendered depth is the analytic depth plus at
// most the tessellation sag along the ray, never less than it by more than the float tolerance.
// Sag normal to the sphere: a half-square's circumradius r gives r^2 / (2R), r = h / sqrt(2) / cos
// (the triangle is tilted by the slope); along a ray it grows by 1 / cos(ray, normal).
TEST_F(DepthRendererTest, SphereCapMatchesAnalyticWithinSag) {
  const MeshHandle cap = renderer_.Upload(SphereCapMesh());
  const double cos_max = std::sqrt(1 - 2 * kCapHalf * kCapHalf / (kSphereRadius * kSphereRadius));
  const double normal_sag = std::pow(kCapStep / cos_max, 2) / (4 * kSphereRadius);
  const Vec3 centre(0, 0, 5.0 - kSphereRadius);
  const View ortho = OrthographicViewAlong(CapBox(), Vec3(0, 0, -1), 128, 1.0);
  for (const View& view : {ortho, PerspectiveAbove(70.0, 128, 40.0)}) {
    const DepthImage image = renderer_.Render(cap, Rigid3d(), view);
    double lowest = 0, worst_excess = -1, largest = 0;
    int checked = 0;
    for (int row = 0; row < image.height; ++row)
      for (int col = 0; col < image.width; ++col) {
        const double expected = RayDepth(view, col, row, SphereImplicit);
        if (!std::isfinite(expected)) continue;  // the ray misses the sphere
        const Vec3 hit = view.UnprojectDepth(Vec2(col, row), expected);
        if (std::abs(hit.x()) > kCapHalf - 0.5 || std::abs(hit.y()) > kCapHalf - 0.5) continue;
        ASSERT_TRUE(image.Covered(col, row)) << col << " " << row;
        const Vec3 ray = (view.UnprojectDepth(Vec2(col, row), expected + 1) - hit).normalized();
        const double cos_ray = std::abs(ray.dot((hit - centre).normalized()));
        const double diff = image.At(col, row) - expected;
        // Depth along the view axis is the ray length times the ray's cosine with that axis.
        const double axis_cos =
            1.0 / (view.UnprojectDepth(Vec2(col, row), expected + 1) - hit).norm();
        const double sag_depth = normal_sag / cos_ray * axis_cos;
        lowest = std::min(lowest, diff);
        largest = std::max(largest, diff);
        worst_excess = std::max(worst_excess, diff - sag_depth);
        ++checked;
      }
    EXPECT_GT(checked, 5000);
    EXPECT_GT(lowest, -1e-4) << "projection " << static_cast<int>(view.projection);
    EXPECT_LT(worst_excess, 1e-4) << "projection " << static_cast<int>(view.projection);
    EXPECT_GT(largest, 0.2 * normal_sag);  // the sag is there: the test would see a bias
  }
}

TEST_F(DepthRendererTest, NearestSurfaceWinsWhateverTheTriangleOrder) {
  Mesh two = Square(-5, 5, -5, 5, 0.0);
  const Mesh upper = Square(-5, 5, -5, 5, 1.0);
  Mesh below_last = upper;  // upper first, then lower
  for (const auto& t : two.triangles)
    below_last.triangles.push_back({t[0] + 4, t[1] + 4, t[2] + 4});
  below_last.vertices.insert(below_last.vertices.end(), two.vertices.begin(), two.vertices.end());
  Mesh upper_last = two;
  for (const auto& t : upper.triangles)
    upper_last.triangles.push_back({t[0] + 4, t[1] + 4, t[2] + 4});
  upper_last.vertices.insert(upper_last.vertices.end(), upper.vertices.begin(),
                             upper.vertices.end());
  Aabb box;
  box.Extend(Vec3(-4, -4, -1));
  box.Extend(Vec3(4, 4, 2));
  const View view = OrthographicViewAlong(box, Vec3(0, 0, -1), 32, 1.0);
  for (const Mesh& mesh : {below_last, upper_last}) {
    const DepthImage image = renderer_.Render(renderer_.Upload(mesh), Rigid3d(), view);
    for (float d : image.depth_mm) EXPECT_NEAR(d, view.EyeDepth(Vec3(0, 0, 1)), 1e-5);
  }
}

TEST_F(DepthRendererTest, EmptyMeshRendersNothing) {
  const MeshHandle empty = renderer_.Upload(Mesh());
  const DepthImage image = renderer_.Render(empty, Rigid3d(), View());
  EXPECT_EQ(image.depth_mm.size(), 256u * 256u);
  EXPECT_EQ(image.CoveredCount(), 0u);
}

// Both GPU reductions (the GPU one and the llvmpipe one) against the CPU reference.
TEST_F(DepthRendererTest, GpuCompareEqualsReadback) {
  EXPECT_EQ(renderer_.Reduction(), context_.Info().software_renderer
                                       ? DepthReduction::kPerInvocation
                                       : DepthReduction::kWorkgroupTree);
  for (DepthReduction reduction :
       {DepthReduction::kWorkgroupTree, DepthReduction::kPerInvocation}) {
    SCOPED_TRACE(ToString(reduction));
    DepthRendererOptions options;
    options.reduction = reduction;
    DepthRenderer renderer(context_, options);
    EXPECT_EQ(renderer.Reduction(), reduction);
    const Mesh cap = SphereCapMesh();
    const MeshHandle fixed = renderer.Upload(cap);
    const MeshHandle moving = renderer.Upload(cap);
    const Rigid3d world_from_moving =
        Rigid3d::FromAxisAngle(Vec3(1, -1, 0.2), 0.01, Vec3(0.3, -0.2, 0.05));
    const View ortho = OrthographicViewAlong(CapBox(), Vec3(0, 0, -1), 200, 1.0);
    for (const View& view : {ortho, PerspectiveAbove(70.0, 160, 40.0)}) {
      for (double trim : {std::numeric_limits<double>::infinity(), 0.1}) {
        const DepthComparison gpu =
            renderer.Compare(fixed, Rigid3d(), moving, world_from_moving, view, trim);
        const DepthComparison cpu =
            renderer.CompareReadback(fixed, Rigid3d(), moving, world_from_moving, view, trim);
        EXPECT_GT(gpu.overlap_count + gpu.trimmed_count, 10000);
        EXPECT_EQ(gpu.overlap_count, cpu.overlap_count);
        EXPECT_EQ(gpu.trimmed_count, cpu.trimmed_count);
        EXPECT_EQ(gpu.fixed_only_count, cpu.fixed_only_count);
        EXPECT_EQ(gpu.moving_only_count, cpu.moving_only_count);
        EXPECT_GT(gpu.sum_squared_mm2, 0);
        EXPECT_NEAR(gpu.sum_squared_mm2, cpu.sum_squared_mm2, 1e-6 * cpu.sum_squared_mm2);
        EXPECT_NEAR(gpu.sum_difference_mm, cpu.sum_difference_mm,
                    1e-6 * std::abs(cpu.sum_difference_mm) + 1e-9);
        if (std::isfinite(trim)) {
          EXPECT_GT(gpu.trimmed_count, 0);
        }
        // The counts add up to the pixels either surface covers.
        const int64_t fixed_covered =
            static_cast<int64_t>(renderer.Render(fixed, Rigid3d(), view).CoveredCount());
        EXPECT_EQ(gpu.overlap_count + gpu.trimmed_count + gpu.fixed_only_count, fixed_covered);
      }
    }
  }
}

TEST_F(DepthRendererTest, IdenticalMeshesCompareToZeroWithFullOverlap) {
  const Mesh cap = SphereCapMesh();
  const MeshHandle a = renderer_.Upload(cap), b = renderer_.Upload(cap);
  const View view = OrthographicViewAlong(CapBox(), Vec3(0.1, 0.2, -1), 128, 1.0);
  const Rigid3d pose = Rigid3d::FromAxisAngle(Vec3(0, 1, 0), 0.05, Vec3(0.5, 0, 0));
  const DepthComparison c = renderer_.Compare(a, pose, b, pose, view);
  EXPECT_EQ(c.sum_squared_mm2, 0.0);
  EXPECT_EQ(c.sum_difference_mm, 0.0);
  EXPECT_EQ(c.overlap_count, static_cast<int64_t>(renderer_.Render(a, pose, view).CoveredCount()));
  EXPECT_EQ(c.fixed_only_count, 0);
  EXPECT_EQ(c.moving_only_count, 0);
  EXPECT_EQ(c.trimmed_count, 0);
  EXPECT_EQ(c.RmsMm(), 0.0);
}

TEST_F(DepthRendererTest, ShiftAlongViewAxisGivesCountTimesShiftSquared) {
  const MeshHandle cap = renderer_.Upload(SphereCapMesh());
  const View view = OrthographicViewAlong(CapBox(), Vec3(0.1, -0.3, -1), 128, 1.0);
  const Vec3 toward_camera = view.view_from_world.rotation.conjugate() * Vec3::UnitZ();
  for (double d : {0.1, 0.003}) {
    const Rigid3d shifted(Eigen::Quaterniond::Identity(), d * toward_camera);
    const DepthComparison c = renderer_.Compare(cap, Rigid3d(), cap, shifted, view);
    const auto n = static_cast<double>(c.overlap_count);
    EXPECT_EQ(c.overlap_count,
              static_cast<int64_t>(renderer_.Render(cap, Rigid3d(), view).CoveredCount()));
    EXPECT_EQ(c.fixed_only_count, 0);  // orthographic: shifting along the axis keeps the silhouette
    EXPECT_EQ(c.moving_only_count, 0);
    EXPECT_NEAR(c.sum_squared_mm2, n * d * d, 1e-3 * n * d * d) << d;
    EXPECT_NEAR(c.sum_difference_mm, -n * d, 1e-3 * n * d) << d;
    EXPECT_NEAR(c.RmsMm(), d, 1e-3 * d);
  }
}

// Fixed [0,10] x [0,10] at z = 0, moving [5,15] x [0,10] at z = 0.5; 0.25 mm pixels whose centres
// avoid the squares' edges.
TEST_F(DepthRendererTest, OffsetSquaresGiveExactPartialOverlapCounts) {
  const MeshHandle fixed = renderer_.Upload(Square(0, 10, 0, 10, 0.0));
  const MeshHandle moving = renderer_.Upload(Square(5, 15, 0, 10, 0.5));
  View view;
  view.half_width_mm = view.half_height_mm = 10.0;
  view.width_px = view.height_px = 80;
  view.near_mm = 1.0;
  view.far_mm = 10.0;
  view.view_from_world = Rigid3d(Eigen::Quaterniond::Identity(), Vec3(-8, -5, -5));  // x [-2, 18]
  for (bool gpu : {true, false}) {
    const DepthComparison c =
        gpu ? renderer_.Compare(fixed, Rigid3d(), moving, Rigid3d(), view)
            : renderer_.CompareReadback(fixed, Rigid3d(), moving, Rigid3d(), view);
    EXPECT_EQ(c.overlap_count, 800);
    EXPECT_EQ(c.fixed_only_count, 800);
    EXPECT_EQ(c.moving_only_count, 800);
    EXPECT_EQ(c.trimmed_count, 0);
    EXPECT_NEAR(c.sum_squared_mm2, 800 * 0.25, 1e-9 * 800);
    EXPECT_NEAR(c.sum_difference_mm, -800 * 0.5, 1e-9 * 800);
  }
}

TEST_F(DepthRendererTest, TrimExcludesOutlierPixels) {
  const MeshHandle fixed = renderer_.Upload(Square(0, 10, 0, 10, 0.0));
  Mesh step = Square(0, 5, 0, 10, 0.1);         // 0.1 mm above the fixed plane
  const Mesh high = Square(5, 10, 0, 10, 2.0);  // 2 mm above: an outlier for a 1 mm trim
  for (const auto& t : high.triangles) step.triangles.push_back({t[0] + 4, t[1] + 4, t[2] + 4});
  step.vertices.insert(step.vertices.end(), high.vertices.begin(), high.vertices.end());
  const MeshHandle moving = renderer_.Upload(step);
  View view;
  view.half_width_mm = view.half_height_mm = 10.0;
  view.width_px = view.height_px = 80;
  view.near_mm = 1.0;
  view.far_mm = 10.0;
  view.view_from_world = Rigid3d(Eigen::Quaterniond::Identity(), Vec3(-8, -5, -5));
  for (bool gpu : {true, false}) {
    auto compare = [&](double trim) {
      return gpu ? renderer_.Compare(fixed, Rigid3d(), moving, Rigid3d(), view, trim)
                 : renderer_.CompareReadback(fixed, Rigid3d(), moving, Rigid3d(), view, trim);
    };
    const DepthComparison trimmed = compare(1.0);
    EXPECT_EQ(trimmed.overlap_count, 800);
    EXPECT_EQ(trimmed.trimmed_count, 800);
    // Float depths of 4.9 and 5 mm carry about 2e-7 mm each: 1e-5 relative on a 0.1 mm step.
    EXPECT_NEAR(trimmed.sum_squared_mm2, 800 * 0.01, 1e-5 * 8);
    const DepthComparison all = compare(std::numeric_limits<double>::infinity());
    EXPECT_EQ(all.overlap_count, 1600);
    EXPECT_EQ(all.trimmed_count, 0);
    EXPECT_NEAR(all.sum_squared_mm2, 800 * 0.01 + 800 * 4.0, 1e-6 * 3208);
  }
  EXPECT_THROW(renderer_.Compare(fixed, Rigid3d(), moving, Rigid3d(), view, 0.0),
               InvalidInputError);
  EXPECT_THROW(renderer_.Compare(fixed, Rigid3d(), moving, Rigid3d(), view, std::nan("")),
               InvalidInputError);
}

// The same cap 100 mm and 10 m away from its frame's origin (in the vertices, or in the pose),
// seen from a view that moves with it, renders the same depths to far below a micrometre: the
// per-mesh origin and the double-precision model-view keep float from seeing the offset.
TEST_F(DepthRendererTest, LargeCoordinatesKeepSubMicrometreDepths) {
  const Mesh cap = SphereCapMesh();
  const View base = OrthographicViewAlong(CapBox(), Vec3(0.1, 0, -1), 128, 1.0);
  const DepthImage reference = renderer_.Render(renderer_.Upload(cap), Rigid3d(), base);
  for (double offset : {100.0, 10000.0}) {
    const Vec3 shift(offset, -offset, offset);
    Mesh far_cap = cap;
    far_cap.Transform(Rigid3d(Eigen::Quaterniond::Identity(), shift));
    View view = base;
    view.view_from_world = base.view_from_world * Rigid3d(Eigen::Quaterniond::Identity(), -shift);
    const DepthImage in_vertices = renderer_.Render(renderer_.Upload(far_cap), Rigid3d(), view);
    const DepthImage in_pose = renderer_.Render(
        renderer_.Upload(cap), Rigid3d(Eigen::Quaterniond::Identity(), shift), view);
    for (const DepthImage* image : {&in_vertices, &in_pose}) {
      ASSERT_EQ(image->CoveredCount(), reference.CoveredCount()) << offset;
      double worst = 0;
      for (size_t i = 0; i < reference.depth_mm.size(); ++i)
        if (!std::isnan(reference.depth_mm[i]))
          worst = std::max(worst, std::abs(double(image->depth_mm[i]) - reference.depth_mm[i]));
      EXPECT_LT(worst, 1e-4) << "offset " << offset << " mm";
    }
  }
}

// The registration's lookup: points on the surface, projected and looked up bilinearly in the
// fixed depth image, give their own eye depth.
TEST_F(DepthRendererTest, BilinearLookupOfProjectedPointsGivesTheirDepth) {
  auto z = [](double x, double y) { return 1.0 + 0.3 * x - 0.2 * y; };
  const MeshHandle plane = renderer_.Upload(HeightField(z, -40, 40, -40, 40, 8, 8));
  const View ortho = OrthographicViewAlong(CapBox(), Vec3(0.2, -0.1, -1), 128, 2.0);
  auto rng = testing::Rng(11);
  std::uniform_real_distribution<double> u(-10, 10);
  for (const View& view : {ortho, PerspectiveAbove(60.0, 128, 35.0)}) {
    const DepthImage image = renderer_.Render(plane, Rigid3d(), view);
    double worst = 0;
    for (int i = 0; i < 500; ++i) {
      const double x = u(rng), y = u(rng);
      const Vec3 p(x, y, z(x, y));
      const Vec2 pixel = view.Project(p);
      const auto d = image.SampleBilinear(pixel.x(), pixel.y());
      ASSERT_TRUE(d.has_value());
      worst = std::max(worst, std::abs(*d - view.EyeDepth(p)));
    }
    // Orthographic: depth is affine in pixel coordinates, bilinear is exact. Perspective: it is
    // not (1/depth is), the lookup errs by the curvature over one pixel.
    EXPECT_LT(worst, view.projection == Projection::kOrthographic ? 2e-5 : 2e-4)
        << "projection " << static_cast<int>(view.projection);
  }
}

TEST_F(DepthRendererTest, FixedDepthIsCachedPerMeshPoseAndView) {
  const MeshHandle fixed = renderer_.Upload(SphereCapMesh());
  const MeshHandle moving = renderer_.Upload(SphereCapMesh());
  const View a = OrthographicViewAlong(CapBox(), Vec3(0, 0, -1), 64, 1.0);
  const View b = OrthographicViewAlong(CapBox(), Vec3(0.3, 0, -1), 64, 1.0);
  const Rigid3d moved(Eigen::Quaterniond::Identity(), Vec3(0, 0, 0.01));
  EXPECT_FALSE(renderer_.Compare(fixed, Rigid3d(), moving, moved, a).fixed_from_cache);
  EXPECT_TRUE(renderer_.Compare(fixed, Rigid3d(), moving, Rigid3d(), a).fixed_from_cache);
  EXPECT_FALSE(renderer_.Compare(fixed, Rigid3d(), moving, moved, b).fixed_from_cache);
  EXPECT_TRUE(renderer_.Compare(fixed, Rigid3d(), moving, moved, a).fixed_from_cache);
  EXPECT_TRUE(renderer_.CompareReadback(fixed, Rigid3d(), moving, moved, b).fixed_from_cache);
  EXPECT_FALSE(renderer_.Compare(fixed, moved, moving, moved, a).fixed_from_cache);  // new pose
  EXPECT_EQ(renderer_.FixedRenderCount(), 3);

  // Releasing a mesh drops its cached images; its handle is then unknown.
  renderer_.Release(fixed);
  EXPECT_EQ(renderer_.NumMeshes(), 1u);
  EXPECT_THROW(renderer_.Compare(fixed, Rigid3d(), moving, moved, a), InvalidInputError);
  EXPECT_THROW(renderer_.Release(fixed), InvalidInputError);
  EXPECT_EQ(renderer_.FixedRenderCount(), 3);

  // A cache of one entry renders again whenever the view changes.
  DepthRendererOptions options;
  options.fixed_cache_capacity = 1;
  DepthRenderer small(context_, options);
  const MeshHandle f = small.Upload(SphereCapMesh());
  for (int i = 0; i < 4; ++i) small.Compare(f, Rigid3d(), f, moved, i % 2 ? a : b);
  EXPECT_EQ(small.FixedRenderCount(), 4);
  options.fixed_cache_capacity = 0;
  EXPECT_THROW(DepthRenderer(context_, options), InvalidInputError);
}

// A mesh rendered once gives the image its handle gives, and leaves nothing uploaded, also when
// the render throws.
TEST_F(DepthRendererTest, RenderingAMeshOnceLeavesNothingUploaded) {
  const Mesh cap = SphereCapMesh();
  const View view = OrthographicViewAlong(cap.Bounds(), Vec3(0, 0, -1), 64, 1.0);
  const MeshHandle handle = renderer_.Upload(cap);
  const DepthImage by_handle = renderer_.Render(handle, Rigid3d(), view);
  renderer_.Release(handle);
  ASSERT_EQ(renderer_.NumMeshes(), 0u);
  const DepthImage once = renderer_.Render(cap, Rigid3d(), view);
  EXPECT_EQ(renderer_.NumMeshes(), 0u);
  ASSERT_EQ(once.depth_mm.size(), by_handle.depth_mm.size());
  for (size_t i = 0; i < once.depth_mm.size(); ++i)
    ASSERT_TRUE(once.depth_mm[i] == by_handle.depth_mm[i] ||
                (std::isnan(once.depth_mm[i]) && std::isnan(by_handle.depth_mm[i])))
        << "pixel " << i;
  View huge;
  huge.width_px = 1 << 20;
  huge.height_px = 4;
  EXPECT_THROW(renderer_.Render(cap, Rigid3d(), huge), RenderError);
  EXPECT_EQ(renderer_.NumMeshes(), 0u);
}

TEST_F(DepthRendererTest, ErrorsAreTypedAndSayWhat) {
  const MeshHandle cap = renderer_.Upload(SphereCapMesh());
  // Unknown handle and invalid input.
  EXPECT_THROW(renderer_.Render(MeshHandle{12345}, Rigid3d(), View()), InvalidInputError);
  View bad;
  bad.near_mm = -1;
  EXPECT_THROW(renderer_.Render(cap, Rigid3d(), bad), InvalidInputError);
  Mesh broken = Square(0, 1, 0, 1, 0);
  broken.triangles.push_back({0, 1, 7});
  EXPECT_THROW(renderer_.Upload(broken), InvalidInputError);
  // Beyond the GL implementation's limits.
  View huge;
  huge.width_px = 1 << 20;
  huge.height_px = 4;
  try {
    renderer_.Render(cap, Rigid3d(), huge);
    FAIL() << "expected RenderError";
  } catch (const RenderError& e) {
    EXPECT_NE(std::string(e.what()).find("exceeds"), std::string::npos) << e.what();
  }
  // Without the context current on this thread.
  context_.ReleaseCurrent();
  try {
    renderer_.Render(cap, Rigid3d(), View());
    FAIL() << "expected RenderError";
  } catch (const RenderError& e) {
    EXPECT_NE(std::string(e.what()).find("not current"), std::string::npos) << e.what();
  }
  EXPECT_THROW(DepthRenderer{context_}, RenderError);
  context_.MakeCurrent();
  EXPECT_NO_THROW(renderer_.Render(cap, Rigid3d(), View()));
  // A moved-from renderer.
  DepthRenderer moved = std::move(renderer_);
  EXPECT_THROW(renderer_.Upload(Mesh()), RenderError);  // NOLINT(bugprone-use-after-move)
  EXPECT_EQ(moved.NumMeshes(), 1u);
}

// One context and one renderer per worker thread; each gives the same image as the main thread.
TEST_F(DepthRendererTest, WorkerThreadsEachWithTheirOwnContext) {
  const Mesh cap = SphereCapMesh();
  const View view = OrthographicViewAlong(CapBox(), Vec3(0, 0.2, -1), 96, 1.0);
  const MeshHandle main_cap = renderer_.Upload(cap);
  const DepthImage reference = renderer_.Render(main_cap, Rigid3d(), view);
  std::vector<DepthImage> results(3);
  std::vector<std::string> errors(3);
  std::vector<std::thread> workers;
  for (int t = 0; t < 3; ++t)
    workers.emplace_back([&, t] {
      try {
        EglContext context(Surfaceless());
        DepthRenderer renderer(context);
        const MeshHandle h = renderer.Upload(cap);
        for (int k = 0; k < 3; ++k) results[t] = renderer.Render(h, Rigid3d(), view);
      } catch (const std::exception& e) {
        errors[t] = e.what();
      }
    });
  for (std::thread& w : workers) w.join();
  for (int t = 0; t < 3; ++t) {
    EXPECT_EQ(errors[t], "");
    ASSERT_EQ(results[t].depth_mm.size(), reference.depth_mm.size());
    for (size_t i = 0; i < reference.depth_mm.size(); ++i) {
      const float a = results[t].depth_mm[i], b = reference.depth_mm[i];
      ASSERT_TRUE((std::isnan(a) && std::isnan(b)) || a == b) << i;
    }
  }
  // The main thread's context still works after the workers' contexts are gone.
  EXPECT_TRUE(context_.IsCurrent());
  EXPECT_EQ(renderer_.Render(main_cap, Rigid3d(), view).CoveredCount(), reference.CoveredCount());
}

// A context may also move to another thread: release it here, make it current there.
TEST_F(DepthRendererTest, ContextHandedToAnotherThread) {
  const MeshHandle cap = renderer_.Upload(SphereCapMesh());
  const View view = OrthographicViewAlong(CapBox(), Vec3(0, 0, -1), 64, 1.0);
  const size_t expected = renderer_.Render(cap, Rigid3d(), view).CoveredCount();
  context_.ReleaseCurrent();
  size_t covered = 0;
  std::string error;
  std::thread worker([&] {
    try {
      context_.MakeCurrent();
      covered = renderer_.Render(cap, Rigid3d(), view).CoveredCount();
      context_.ReleaseCurrent();
    } catch (const std::exception& e) {
      error = e.what();
    }
  });
  worker.join();
  EXPECT_EQ(error, "");
  EXPECT_EQ(covered, expected);
  context_.MakeCurrent();
  EXPECT_EQ(renderer_.Render(cap, Rigid3d(), view).CoveredCount(), expected);
}

}  // namespace
}  // namespace lensqc::render
