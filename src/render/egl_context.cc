#include "render/egl_context.h"

// libepoxy's headers, never the system <EGL/egl.h> (its KHRONOS_* types clash with <epoxy/gl.h>).
#include <epoxy/egl.h>
#include <epoxy/gl.h>

#include <cstdlib>
#include <map>
#include <mutex>
#include <sstream>
#include <utility>
#include <vector>

#include "core/errors.h"
#include "core/log.h"

namespace lensqc::render {
namespace {

std::string EglErrorString(EGLint code) {
  switch (code) {
    case EGL_SUCCESS:
      return "EGL_SUCCESS";
    case EGL_NOT_INITIALIZED:
      return "EGL_NOT_INITIALIZED";
    case EGL_BAD_ACCESS:
      return "EGL_BAD_ACCESS";
    case EGL_BAD_ALLOC:
      return "EGL_BAD_ALLOC";
    case EGL_BAD_ATTRIBUTE:
      return "EGL_BAD_ATTRIBUTE";
    case EGL_BAD_CONTEXT:
      return "EGL_BAD_CONTEXT";
    case EGL_BAD_CONFIG:
      return "EGL_BAD_CONFIG";
    case EGL_BAD_CURRENT_SURFACE:
      return "EGL_BAD_CURRENT_SURFACE";
    case EGL_BAD_DISPLAY:
      return "EGL_BAD_DISPLAY";
    case EGL_BAD_DEVICE_EXT:
      return "EGL_BAD_DEVICE_EXT";
    case EGL_BAD_SURFACE:
      return "EGL_BAD_SURFACE";
    case EGL_BAD_MATCH:
      return "EGL_BAD_MATCH";
    case EGL_BAD_PARAMETER:
      return "EGL_BAD_PARAMETER";
    case EGL_BAD_NATIVE_PIXMAP:
      return "EGL_BAD_NATIVE_PIXMAP";
    case EGL_BAD_NATIVE_WINDOW:
      return "EGL_BAD_NATIVE_WINDOW";
    case EGL_CONTEXT_LOST:
      return "EGL_CONTEXT_LOST";
    default:
      break;
  }
  std::ostringstream out;
  out << "EGL error 0x" << std::hex << code;
  return out.str();
}

// "<call> failed: EGL_BAD_MATCH".
std::string EglFailure(const std::string& call) {
  return call + " failed: " + EglErrorString(eglGetError());
}

bool HasExtension(const char* list, const std::string& name) {
  if (list == nullptr) return false;
  std::istringstream words(list);
  std::string word;
  while (words >> word)
    if (word == name) return true;
  return false;
}

const char* ClientExtensions() {
  // Null without EGL_EXT_client_extensions; eglGetError() is then EGL_BAD_DISPLAY, which we clear.
  const char* list = eglQueryString(EGL_NO_DISPLAY, EGL_EXTENSIONS);
  if (list == nullptr) eglGetError();
  return list;
}

// eglInitialize/eglTerminate per display, counted: eglGetPlatformDisplayEXT returns the same
// EGLDisplay for the same device, and eglTerminate would invalidate every other EglContext on it.
std::mutex g_display_mutex;
std::map<EGLDisplay, int> g_display_users;

void AcquireDisplay(EGLDisplay display, const std::string& what) {
  std::lock_guard<std::mutex> lock(g_display_mutex);
  int& users = g_display_users[display];
  if (users == 0) {
    EGLint major = 0, minor = 0;
    if (!eglInitialize(display, &major, &minor)) {
      g_display_users.erase(display);
      throw RenderError(what + ": " + EglFailure("eglInitialize"));
    }
  }
  ++users;
}

void ReleaseDisplay(EGLDisplay display) {
  std::lock_guard<std::mutex> lock(g_display_mutex);
  auto it = g_display_users.find(display);
  if (it == g_display_users.end()) return;
  if (--it->second == 0) {
    eglTerminate(display);
    g_display_users.erase(it);
  }
}

// eglGetCurrentContext answers for the thread's bound client API, which is OpenGL ES on a fresh
// thread: bind desktop OpenGL first.
EGLContext CurrentOpenGlContext() {
  if (eglQueryAPI() != EGL_OPENGL_API) eglBindAPI(EGL_OPENGL_API);
  return eglGetCurrentContext();
}

bool IsSoftwareRendererName(const std::string& renderer) {
  for (const char* name : {"llvmpipe", "softpipe", "swrast", "SwiftShader"})
    if (renderer.find(name) != std::string::npos) return true;
  return false;
}

std::string GlString(GLenum name) {
  const GLubyte* s = glGetString(name);
  return s ? reinterpret_cast<const char*>(s) : "";
}

// One display to try: its EGLDisplay and how it is described in the info and in messages.
struct Candidate {
  EglPlatform platform = EglPlatform::kSurfaceless;
  EGLDisplay display = EGL_NO_DISPLAY;
  int device_index = -1;
  std::string device_description;
  bool software_device = false;
  std::string what;  // "EGL device 0 (/dev/dri/card0)", "Mesa surfaceless display"
};

struct DeviceList {
  std::vector<Candidate> hardware;
  std::vector<Candidate> software;
  std::string problem;  // why there are none, if so
};

DeviceList ListDevices(int only_index) {
  DeviceList list;
  const char* client = ClientExtensions();
  if (!HasExtension(client, "EGL_EXT_platform_device") ||
      !HasExtension(client, "EGL_EXT_platform_base") ||
      !(HasExtension(client, "EGL_EXT_device_enumeration") ||
        HasExtension(client, "EGL_EXT_device_base"))) {
    list.problem = "EGL_EXT_platform_device or EGL_EXT_device_enumeration is not supported";
    return list;
  }
  EGLint count = 0;
  if (!eglQueryDevicesEXT(0, nullptr, &count)) {
    list.problem = EglFailure("eglQueryDevicesEXT");
    return list;
  }
  std::vector<EGLDeviceEXT> devices(static_cast<size_t>(std::max(count, 0)));
  if (count > 0 && !eglQueryDevicesEXT(count, devices.data(), &count)) {
    list.problem = EglFailure("eglQueryDevicesEXT");
    return list;
  }
  devices.resize(static_cast<size_t>(std::max(count, 0)));
  if (only_index >= static_cast<int>(devices.size())) {
    list.problem = Str("EGL device ", only_index, " requested but ", devices.size(), " listed");
    return list;
  }
  for (int i = 0; i < static_cast<int>(devices.size()); ++i) {
    if (only_index >= 0 && i != only_index) continue;
    Candidate c;
    c.platform = EglPlatform::kDevice;
    c.device_index = i;
    const char* ext = eglQueryDeviceStringEXT(devices[i], EGL_EXTENSIONS);
    if (ext == nullptr) eglGetError();
    c.software_device = HasExtension(ext, "EGL_MESA_device_software");
    if (HasExtension(ext, "EGL_EXT_device_drm")) {
      const char* file = eglQueryDeviceStringEXT(devices[i], EGL_DRM_DEVICE_FILE_EXT);
      if (file == nullptr) eglGetError();
      if (file != nullptr) c.device_description = file;
    }
    if (c.device_description.empty() && c.software_device) c.device_description = "software device";
    c.what = Str("EGL device ", i, c.device_description.empty() ? "" : " (", c.device_description,
                 c.device_description.empty() ? "" : ")");
    c.display = eglGetPlatformDisplayEXT(EGL_PLATFORM_DEVICE_EXT, devices[i], nullptr);
    if (c.display == EGL_NO_DISPLAY) {
      LogDebug(c.what, ": ", EglFailure("eglGetPlatformDisplayEXT"));
      continue;
    }
    (c.software_device ? list.software : list.hardware).push_back(std::move(c));
  }
  if (list.hardware.empty() && list.software.empty() && list.problem.empty())
    list.problem = "no usable EGL device listed";
  return list;
}

// The surfaceless candidate, or a reason why there is none.
std::pair<std::vector<Candidate>, std::string> SurfacelessCandidate() {
  const char* client = ClientExtensions();
  if (!HasExtension(client, "EGL_MESA_platform_surfaceless") ||
      !HasExtension(client, "EGL_EXT_platform_base"))
    return {{}, "EGL_MESA_platform_surfaceless is not supported"};
  Candidate c;
  c.platform = EglPlatform::kSurfaceless;
  c.what = "Mesa surfaceless display";
  c.display = eglGetPlatformDisplayEXT(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
  if (c.display == EGL_NO_DISPLAY) return {{}, EglFailure("eglGetPlatformDisplayEXT(surfaceless)")};
  return {{c}, ""};
}

EglPlatform ResolvePlatform(EglPlatform requested) {
  if (requested != EglPlatform::kAuto) return requested;
  const char* env = std::getenv("LENSQC_EGL_PLATFORM");
  if (env == nullptr || *env == '\0') return EglPlatform::kAuto;
  return ParseEglPlatform(env, "environment variable LENSQC_EGL_PLATFORM");
}

}  // namespace

const char* ToString(EglPlatform platform) {
  switch (platform) {
    case EglPlatform::kAuto:
      return "auto";
    case EglPlatform::kDevice:
      return "device";
    case EglPlatform::kSurfaceless:
      return "surfaceless";
  }
  return "?";
}

EglPlatform ParseEglPlatform(const std::string& text, const std::string& what) {
  for (EglPlatform p : {EglPlatform::kAuto, EglPlatform::kDevice, EglPlatform::kSurfaceless})
    if (text == ToString(p)) return p;
  throw InvalidInputError(what + ": '" + text + "' is not one of auto, device, surfaceless");
}

void EglContextOptions::Validate() const {
  if (platform != EglPlatform::kAuto && platform != EglPlatform::kDevice &&
      platform != EglPlatform::kSurfaceless)
    throw InvalidInputError("EglContextOptions.platform: not a known platform");
  if (device_index < -1)
    throw InvalidInputError(Str("EglContextOptions.device_index: ", device_index,
                                " (must be -1 for any, or a device index >= 0)"));
}

struct EglContext::Impl {
  EGLDisplay display = EGL_NO_DISPLAY;
  EGLContext context = EGL_NO_CONTEXT;
  EglContextInfo info;

  ~Impl() {
    if (context != EGL_NO_CONTEXT) {
      if (CurrentOpenGlContext() == context)
        eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT);
      eglDestroyContext(display, context);
    }
    if (display != EGL_NO_DISPLAY) ReleaseDisplay(display);
  }

  // Initializes `c.display`, creates and makes current a core context. Throws RenderError; on
  // failure everything acquired here is released again.
  void Open(const Candidate& c) {
    AcquireDisplay(c.display, c.what);
    display = c.display;  // from here on ~Impl releases it
    info.platform = c.platform;
    info.device_index = c.device_index;
    info.device_description = c.device_description;
    const char* vendor = eglQueryString(display, EGL_VENDOR);
    const char* version = eglQueryString(display, EGL_VERSION);
    info.egl_vendor = vendor ? vendor : "";
    info.egl_version = version ? version : "";

    const char* ext = eglQueryString(display, EGL_EXTENSIONS);
    for (const char* needed :
         {"EGL_KHR_create_context", "EGL_KHR_no_config_context", "EGL_KHR_surfaceless_context"})
      if (!HasExtension(ext, needed))
        throw RenderError(Str(c.what, ": ", needed, " is not supported (EGL ", info.egl_version,
                              ", ", info.egl_vendor, ")"));
    if (!eglBindAPI(EGL_OPENGL_API)) throw RenderError(c.what + ": " + EglFailure("eglBindAPI"));

    std::string attempts;
    for (int minor : {5, 4, 3}) {
      const EGLint attribs[] = {EGL_CONTEXT_MAJOR_VERSION,
                                4,
                                EGL_CONTEXT_MINOR_VERSION,
                                minor,
                                EGL_CONTEXT_OPENGL_PROFILE_MASK,
                                EGL_CONTEXT_OPENGL_CORE_PROFILE_BIT,
                                EGL_NONE};
      context = eglCreateContext(display, EGL_NO_CONFIG_KHR, EGL_NO_CONTEXT, attribs);
      if (context != EGL_NO_CONTEXT) break;
      attempts += Str(" 4.", minor, ": ", EglErrorString(eglGetError()), ";");
    }
    if (context == EGL_NO_CONTEXT)
      throw RenderError(c.what + ": eglCreateContext for OpenGL 4.3+ core failed:" + attempts);
    if (!eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, context))
      throw RenderError(c.what + ": " + EglFailure("eglMakeCurrent (surfaceless)"));

    glGetIntegerv(GL_MAJOR_VERSION, &info.gl_major);
    glGetIntegerv(GL_MINOR_VERSION, &info.gl_minor);
    info.gl_vendor = GlString(GL_VENDOR);
    info.gl_renderer = GlString(GL_RENDERER);
    info.gl_version = GlString(GL_VERSION);
    info.software_renderer = c.software_device || IsSoftwareRendererName(info.gl_renderer);
    if (info.gl_major * 10 + info.gl_minor < 43)
      throw RenderError(Str(c.what, ": OpenGL ", info.gl_major, ".", info.gl_minor,
                            " context, 4.3 core is the minimum (", info.gl_renderer, ")"));
  }
};

EglContext::EglContext(const EglContextOptions& options) {
  options.Validate();
  const EglPlatform platform = ResolvePlatform(options.platform);

  // Candidates in order of preference.
  std::vector<Candidate> candidates;
  std::string problems;
  auto note = [&problems](const std::string& s) {
    if (!s.empty()) problems += (problems.empty() ? "" : "; ") + s;
  };
  if (platform == EglPlatform::kAuto || platform == EglPlatform::kDevice) {
    DeviceList devices = ListDevices(options.device_index);
    note(devices.problem);
    for (Candidate& c : devices.hardware) candidates.push_back(std::move(c));
    if (platform == EglPlatform::kAuto) {
      auto [surfaceless, problem] = SurfacelessCandidate();
      note(problem);
      for (Candidate& c : surfaceless) candidates.push_back(std::move(c));
    }
    for (Candidate& c : devices.software) candidates.push_back(std::move(c));
  } else {
    auto [surfaceless, problem] = SurfacelessCandidate();
    note(problem);
    candidates = std::move(surfaceless);
  }

  for (const Candidate& c : candidates) {
    auto impl = std::make_unique<Impl>();
    try {
      impl->Open(c);
    } catch (const RenderError& e) {
      LogDebug("EGL: ", e.what());
      note(e.what());
      continue;  // ~Impl releases what Open acquired
    }
    impl_ = std::move(impl);
    const EglContextInfo& info = impl_->info;
    LogInfo("EGL platform ", ToString(info.platform), " (", c.what, "): GL_RENDERER ",
            info.gl_renderer, ", GL_VERSION ", info.gl_version);
    LogDebug("EGL: vendor ", info.egl_vendor, ", EGL ", info.egl_version, ", GL_VENDOR ",
             info.gl_vendor, ", context ", info.gl_major, ".", info.gl_minor, " core");
    return;
  }
  throw RenderError(Str("no EGL context could be created (platform ", ToString(platform),
                        "): ", problems.empty() ? "nothing to try" : problems));
}

EglContext::~EglContext() = default;
EglContext::EglContext(EglContext&& other) noexcept = default;
EglContext& EglContext::operator=(EglContext&& other) noexcept = default;

const EglContextInfo& EglContext::Info() const {
  if (!impl_) throw RenderError("EglContext: used after being moved from");
  return impl_->info;
}

void EglContext::MakeCurrent() const {
  if (!impl_) throw RenderError("EglContext: used after being moved from");
  if (!eglBindAPI(EGL_OPENGL_API)) throw RenderError("EglContext: " + EglFailure("eglBindAPI"));
  if (!eglMakeCurrent(impl_->display, EGL_NO_SURFACE, EGL_NO_SURFACE, impl_->context))
    throw RenderError("EglContext: " + EglFailure("eglMakeCurrent") +
                      " (is the context current on another thread?)");
}

void EglContext::ReleaseCurrent() const {
  if (!impl_) throw RenderError("EglContext: used after being moved from");
  if (!IsCurrent()) return;
  if (!eglMakeCurrent(impl_->display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT))
    throw RenderError("EglContext: " + EglFailure("eglMakeCurrent(EGL_NO_CONTEXT)"));
}

bool EglContext::IsCurrent() const {
  return impl_ && impl_->context != EGL_NO_CONTEXT && CurrentOpenGlContext() == impl_->context;
}

}  // namespace lensqc::render
