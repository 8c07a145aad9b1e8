// A headless OpenGL context through EGL: no window, no display server. It opens a GPU through
// EGL_EXT_platform_device where one is listed, else Mesa's surfaceless platform (llvmpipe on a
// machine without a GPU), and creates an OpenGL 4.3+ core context with EGL_NO_CONFIG_KHR that is
// made current without a surface (the renderer draws into its own framebuffer objects).
//
// Minimum OpenGL version: 4.3 core (compute shaders and shader storage buffers for the on-GPU
// reduction of DepthRenderer::Compare; double precision in shaders is core since 4.0). 4.5 is asked
// for first; drivers return the highest version compatible with the request.
//
// Threads: an EGL context is current on at most one thread at a time, and GL calls go to the
// context current on the calling thread. A batch with several worker threads gives each worker its
// own EglContext (and its own DepthRenderer), created on that worker thread, used only there and
// destroyed there (renderer first). GL objects are not shared between contexts. Creating contexts
// on several threads at once is safe; the EGL display is shared and reference-counted.
#pragma once

#include <memory>
#include <string>

namespace lensqc::render {

// Which EGL platform opens the graphics device.
enum class EglPlatform {
  kAuto,         // a hardware EGL device, else Mesa surfaceless, else a software EGL device
  kDevice,       // EGL_EXT_platform_device only: hardware devices first, then software ones
  kSurfaceless,  // EGL_MESA_platform_surfaceless only (Mesa's default driver, llvmpipe without GPU)
};

// "auto", "device" or "surfaceless".
const char* ToString(EglPlatform platform);
// Parses the names ToString gives; throws InvalidInputError naming `what` for anything else.
EglPlatform ParseEglPlatform(const std::string& text, const std::string& what);

struct EglContextOptions {
  // kAuto lets the environment variable LENSQC_EGL_PLATFORM (auto|device|surfaceless) decide, and
  // chooses automatically where it is unset or "auto"; any other value here wins over the variable.
  EglPlatform platform = EglPlatform::kAuto;
  // With the device platform: use only this index of eglQueryDevicesEXT's list; -1 tries them all.
  int device_index = -1;

  // Throws InvalidInputError naming the field.
  void Validate() const;
};

// What was opened, for logs and reports.
struct EglContextInfo {
  EglPlatform platform = EglPlatform::kSurfaceless;  // the platform used (never kAuto)
  int device_index = -1;           // index in eglQueryDevicesEXT's list; -1 for surfaceless
  std::string device_description;  // DRM device file or "software device"; empty if unknown
  bool software_renderer = false;  // llvmpipe/softpipe/swrast or an EGL software device
  std::string egl_vendor;          // EGL_VENDOR
  std::string egl_version;         // EGL_VERSION
  std::string gl_vendor;           // GL_VENDOR
  std::string gl_renderer;         // GL_RENDERER, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)"
  std::string gl_version;          // GL_VERSION
  int gl_major = 0;                // GL_MAJOR_VERSION of the context
  int gl_minor = 0;                // GL_MINOR_VERSION of the context
};

// Owns one EGL display reference and one OpenGL context. Move-only. The constructor makes the
// context current on the calling thread; the destructor releases it (if current on the calling
// thread) and destroys it. Every failure throws RenderError with eglGetError() as text.
class EglContext {
 public:
  // Throws InvalidInputError for invalid options or LENSQC_EGL_PLATFORM values, RenderError when
  // no platform/device gives a usable context (the message lists every attempt).
  explicit EglContext(const EglContextOptions& options = {});
  ~EglContext();
  EglContext(EglContext&& other) noexcept;
  EglContext& operator=(EglContext&& other) noexcept;
  EglContext(const EglContext&) = delete;
  EglContext& operator=(const EglContext&) = delete;

  // Throws RenderError on a moved-from object.
  const EglContextInfo& Info() const;

  // Makes the context current on the calling thread (it must not be current on another thread).
  // Throws RenderError.
  void MakeCurrent() const;
  // Detaches the context from the calling thread so that another thread may make it current.
  // Throws RenderError.
  void ReleaseCurrent() const;
  // Whether this context is current on the calling thread (false on a moved-from object).
  bool IsCurrent() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace lensqc::render
