#include "render/egl_context.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::render {
namespace {

// Sets an environment variable for the test's lifetime (ctest runs each test in its own process).
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const char* value) : name_(name) {
    const char* old = std::getenv(name);
    if (old) old_ = old;
    had_ = old != nullptr;
    setenv(name, value, 1);
  }
  ~ScopedEnv() {
    if (had_)
      setenv(name_.c_str(), old_.c_str(), 1);
    else
      unsetenv(name_.c_str());
  }

 private:
  std::string name_, old_;
  bool had_ = false;
};

TEST(EglContext, SurfacelessContextLogsRendererAndVersion) {
  const LogLevel level = GetLogLevel();
  SetLogLevel(LogLevel::kInfo);
  ::testing::internal::CaptureStderr();
  EglContextOptions options;
  options.platform = EglPlatform::kSurfaceless;
  EglContext context(options);
  const std::string log = ::testing::internal::GetCapturedStderr();
  SetLogLevel(level);

  const EglContextInfo& info = context.Info();
  EXPECT_EQ(info.platform, EglPlatform::kSurfaceless);
  EXPECT_EQ(info.device_index, -1);
  EXPECT_GE(info.gl_major * 10 + info.gl_minor, 43);
  EXPECT_FALSE(info.gl_renderer.empty());
  EXPECT_FALSE(info.gl_version.empty());
  EXPECT_TRUE(context.IsCurrent());
  EXPECT_NE(log.find("GL_RENDERER " + info.gl_renderer), std::string::npos) << log;
  EXPECT_NE(log.find("GL_VERSION " + info.gl_version), std::string::npos) << log;
  EXPECT_NE(log.find("platform surfaceless"), std::string::npos) << log;
  std::cout << "renderer: " << info.gl_renderer << ", " << info.gl_version << "\n";
}

TEST(EglContext, AutoPlatformOpensSomething) {
  EglContext context;
  EXPECT_NE(context.Info().platform, EglPlatform::kAuto);
  EXPECT_TRUE(context.IsCurrent());
}

TEST(EglContext, EnvironmentVariableChoosesPlatform) {
  {
    ScopedEnv env("LENSQC_EGL_PLATFORM", "surfaceless");
    EglContext context;  // options say kAuto: the variable decides
    EXPECT_EQ(context.Info().platform, EglPlatform::kSurfaceless);
  }
  {
    ScopedEnv env("LENSQC_EGL_PLATFORM", "gpu-please");
    try {
      EglContext context;
      FAIL() << "expected InvalidInputError";
    } catch (const InvalidInputError& e) {
      EXPECT_NE(std::string(e.what()).find("LENSQC_EGL_PLATFORM"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("gpu-please"), std::string::npos) << e.what();
    }
  }
}

TEST(EglContext, ExplicitOptionWinsOverEnvironment) {
  ScopedEnv env("LENSQC_EGL_PLATFORM", "gpu-please");  // not even looked at
  EglContextOptions options;
  options.platform = EglPlatform::kSurfaceless;
  EglContext context(options);
  EXPECT_EQ(context.Info().platform, EglPlatform::kSurfaceless);
}

// The device platform lists Mesa's software device where there is no GPU; where EGL lists no
// device at all it must fail with a RenderError that says why, never crash.
TEST(EglContext, DevicePlatformOpensADeviceOrSaysWhy) {
  EglContextOptions options;
  options.platform = EglPlatform::kDevice;
  try {
    EglContext context(options);
    EXPECT_EQ(context.Info().platform, EglPlatform::kDevice);
    EXPECT_GE(context.Info().device_index, 0);
    std::cout << "device " << context.Info().device_index << " ("
              << context.Info().device_description << "): " << context.Info().gl_renderer << "\n";
  } catch (const RenderError& e) {
    EXPECT_NE(std::string(e.what()).find("platform device"), std::string::npos) << e.what();
    std::cout << "no device platform here: " << e.what() << "\n";
  }
}

TEST(EglContext, MissingDeviceIsARenderErrorWithMessage) {
  EglContextOptions options;
  options.platform = EglPlatform::kDevice;
  options.device_index = 999;
  try {
    EglContext context(options);
    FAIL() << "expected RenderError";
  } catch (const RenderError& e) {
    EXPECT_NE(std::string(e.what()).find("no EGL context could be created"), std::string::npos);
    EXPECT_GT(std::string(e.what()).size(), 40u) << e.what();
  }
}

TEST(EglContext, OptionsAndNamesAreValidated) {
  EglContextOptions options;
  options.device_index = -2;
  EXPECT_THROW(options.Validate(), InvalidInputError);
  EXPECT_THROW(EglContext{options}, InvalidInputError);
  for (EglPlatform p : {EglPlatform::kAuto, EglPlatform::kDevice, EglPlatform::kSurfaceless})
    EXPECT_EQ(ParseEglPlatform(ToString(p), "test"), p);
  EXPECT_THROW(ParseEglPlatform("Device", "test"), InvalidInputError);
}

TEST(EglContext, MoveReleaseAndMakeCurrent) {
  EglContextOptions options;
  options.platform = EglPlatform::kSurfaceless;
  EglContext a(options);
  EglContext b = std::move(a);
  EXPECT_FALSE(a.IsCurrent());  // NOLINT(bugprone-use-after-move): moved-from state is defined
  EXPECT_THROW(a.Info(), RenderError);
  EXPECT_THROW(a.MakeCurrent(), RenderError);
  EXPECT_TRUE(b.IsCurrent());
  b.ReleaseCurrent();
  EXPECT_FALSE(b.IsCurrent());
  b.MakeCurrent();
  EXPECT_TRUE(b.IsCurrent());

  // Two contexts on one thread: the last made current is the current one; destroying one leaves
  // the other usable (the shared display is reference-counted, not terminated).
  {
    EglContext c(options);
    EXPECT_TRUE(c.IsCurrent());
    EXPECT_FALSE(b.IsCurrent());
  }
  b.MakeCurrent();
  EXPECT_TRUE(b.IsCurrent());
}

}  // namespace
}  // namespace lensqc::render
