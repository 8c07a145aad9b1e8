// RenderSession and BackgroundRenderSession: one owner of a context and its renderer, made here
// or on a second thread and handed over.
#include "render/render_session.h"

#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <thread>
#include <utility>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::render {
namespace {

EglContextOptions Surfaceless() {
  EglContextOptions o;
  o.platform = EglPlatform::kSurfaceless;
  return o;
}

// A small mesh whose depth image has covered pixels.
Mesh UnitSquare() {
  Mesh m;
  m.vertices = {Vec3(-1, -1, 0), Vec3(1, -1, 0), Vec3(1, 1, 0.1), Vec3(-1, 1, 0.1)};
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  return m;
}

size_t CoveredPixels(DepthRenderer& renderer) {
  const Mesh m = UnitSquare();
  return renderer.Render(m, Rigid3d(), OrthographicViewAlong(m.Bounds(), Vec3(0, 0, -1), 16, 0.1))
      .CoveredCount();
}

TEST(RenderSession, RendersAndMovesWithItsContext) {
  RenderSession session(Surfaceless());
  EXPECT_TRUE(session.Context().IsCurrent());
  EXPECT_GT(CoveredPixels(session.Renderer()), 0u);
  RenderSession moved = std::move(session);
  EXPECT_GT(CoveredPixels(moved.Renderer()), 0u);
  EXPECT_THROW(session.Renderer(), RenderError);  // NOLINT(bugprone-use-after-move): on purpose
  // A second session's context is current now; assigning frees its renderer while it is, and
  // the first session's context is made current again to draw.
  RenderSession other(Surfaceless());
  EXPECT_FALSE(moved.Context().IsCurrent());
  other = std::move(moved);
  other.Context().MakeCurrent();
  EXPECT_GT(CoveredPixels(other.Renderer()), 0u);
}

TEST(BackgroundRenderSession, HandsTheSessionToThisThreadAndReplaysItsLog) {
  const LogLevel level = GetLogLevel();
  SetLogLevel(LogLevel::kInfo);
  ::testing::internal::CaptureStderr();
  BackgroundRenderSession background;
  background.Start(Surfaceless());
  // The maker's lines are held until Take: nothing of them yet when it is done.
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  LogInfo("before take");
  DepthRenderer& renderer = background.Take();
  const std::string log = ::testing::internal::GetCapturedStderr();
  SetLogLevel(level);
  EXPECT_GT(CoveredPixels(renderer), 0u);
  const size_t before = log.find("before take"), renderer_line = log.find("GL_RENDERER");
  ASSERT_NE(before, std::string::npos) << log;
  ASSERT_NE(renderer_line, std::string::npos) << log;
  EXPECT_LT(before, renderer_line) << log;
  EXPECT_EQ(&background.Take(), &renderer);  // taken once, kept
  background.Destroy();
  EXPECT_THROW(background.Take(), RenderError);  // destroyed: nothing to take
}

TEST(BackgroundRenderSession, StartedButNotTakenIsFreedAndAFailureIsThrownByTake) {
  {
    BackgroundRenderSession background;
    background.Start(Surfaceless());
  }  // joined and freed by the destructor
  BackgroundRenderSession failing;
  EglContextOptions bad;
  bad.platform = EglPlatform::kDevice;
  bad.device_index = 9999;  // no such device
  failing.Start(bad);
  EXPECT_THROW(failing.Take(), RenderError);
}

}  // namespace
}  // namespace lensqc::render
