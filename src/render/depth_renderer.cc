#include "render/depth_renderer.h"

// libepoxy's headers, never the system <EGL/egl.h> (its KHRONOS_* types clash with <epoxy/gl.h>).
#include <epoxy/egl.h>
#include <epoxy/gl.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/errors.h"
#include "core/log.h"
#include "core/timer.h"

namespace lensqc::render {
namespace {

// The two reduction layouts (see DepthReduction in the header). Workgroup tree: 256 invocations
// per group, each striding over at least kPixelsPerInvocation pixels, at most kMaxTreeGroups
// partial sums. Per invocation: 64 invocations per group, a few groups, one partial each.
constexpr int kTreeLocalSize = 256;
constexpr int kMaxTreeGroups = 1024;
constexpr int kPixelsPerInvocation = 16;
constexpr int kFlatLocalSize = 64;
constexpr int kMaxFlatGroups = 64;

// The vertex transform comes from double precision on the CPU (clip_from_local, depth_row); the
// vertices are small numbers relative to the mesh's origin, so float keeps nanometres here.
const char* const kRenderVertexShader = R"(#version 430 core
layout(location = 0) in vec3 position_local;
uniform mat4 clip_from_local;
uniform vec4 depth_row;  // eye depth = dot(depth_row, (position_local, 1)) = -z in the view frame
out float eye_depth;
void main() {
  vec4 p = vec4(position_local, 1.0);
  gl_Position = clip_from_local * p;
  eye_depth = dot(depth_row, p);
}
)";

// Eye depth is affine over a planar triangle in eye space, so perspective-correct interpolation
// (the default) gives it exactly at the pixel centre, up to float rounding.
const char* const kRenderFragmentShader = R"(#version 430 core
in float eye_depth;
layout(location = 0) out float depth_out;
void main() { depth_out = eye_depth; }
)";

// Classifies each pixel and sums in double: the same arithmetic as the CPU reference (and, as
// differences of floats squared are exact in double and their sums over an image stay far below
// 2^53 units, usually bit-identical to it). Each invocation sums the pixels i, i + T, i + 2T, ...
// (T invocations in all, so neighbouring invocations read neighbouring texels). With
// WORKGROUP_TREE the group then adds its invocations' sums in shared memory and writes one
// partial; without it each invocation writes its own partial. The version line and the two
// #defines are put in front of this text.
const char* const kReduceShaderBody = R"(
layout(local_size_x = LOCAL_SIZE) in;
layout(r32f, binding = 0) readonly uniform image2D fixed_depth;
layout(r32f, binding = 1) readonly uniform image2D moving_depth;
uniform ivec2 image_size;
uniform double trim_depth;
struct Partial {
  double sum_squared;
  double sum_difference;
  uint overlap;
  uint trimmed;
  uint fixed_only;
  uint moving_only;
};
layout(std430, binding = 0) writeonly buffer Partials { Partial partials[]; };
#if WORKGROUP_TREE
shared double s_squared[LOCAL_SIZE];
shared double s_difference[LOCAL_SIZE];
shared uvec4 s_counts[LOCAL_SIZE];
#endif
void main() {
  uint width = uint(image_size.x);
  uint n = width * uint(image_size.y);
  uint stride = gl_NumWorkGroups.x * gl_WorkGroupSize.x;
  double squared = 0.0lf;
  double difference = 0.0lf;
  uvec4 counts = uvec4(0u);  // overlap, trimmed, fixed only, moving only
  // Pixel i = (x, y) is stepped by the stride without a division per pixel (integer division is
  // not vectorised on CPUs: it dominated the pass on llvmpipe).
  uint x = gl_GlobalInvocationID.x % width, y = gl_GlobalInvocationID.x / width;
  uint step_x = stride % width, step_y = stride / width;
  for (uint i = gl_GlobalInvocationID.x; i < n; i += stride) {
    ivec2 p = ivec2(int(x), int(y));
    x += step_x;
    y += step_y;
    if (x >= width) {
      x -= width;
      y += 1u;
    }
    float z_fixed = imageLoad(fixed_depth, p).r;
    float z_moving = imageLoad(moving_depth, p).r;
    bool has_fixed = z_fixed > 0.0;  // 0 is the clear value: no surface
    bool has_moving = z_moving > 0.0;
    if (has_fixed && has_moving) {
      double d = double(z_moving) - double(z_fixed);
      if (abs(d) > trim_depth) {
        counts.y += 1u;
      } else {
        squared += d * d;
        difference += d;
        counts.x += 1u;
      }
    } else if (has_fixed) {
      counts.z += 1u;
    } else if (has_moving) {
      counts.w += 1u;
    }
  }
#if WORKGROUP_TREE
  uint tid = gl_LocalInvocationID.x;
  s_squared[tid] = squared;
  s_difference[tid] = difference;
  s_counts[tid] = counts;
  memoryBarrierShared();
  barrier();
  for (uint s = gl_WorkGroupSize.x / 2u; s > 0u; s >>= 1) {
    if (tid < s) {
      s_squared[tid] += s_squared[tid + s];
      s_difference[tid] += s_difference[tid + s];
      s_counts[tid] += s_counts[tid + s];
    }
    memoryBarrierShared();
    barrier();
  }
  if (tid == 0u) {
    partials[gl_WorkGroupID.x] = Partial(s_squared[0], s_difference[0], s_counts[0].x,
                                         s_counts[0].y, s_counts[0].z, s_counts[0].w);
  }
#else
  partials[gl_GlobalInvocationID.x] =
      Partial(squared, difference, counts.x, counts.y, counts.z, counts.w);
#endif
}
)";

// Mirrors the std430 layout of `Partial` above (doubles first, so no padding).
struct Partial {
  double sum_squared;
  double sum_difference;
  uint32_t overlap;
  uint32_t trimmed;
  uint32_t fixed_only;
  uint32_t moving_only;
};
static_assert(sizeof(Partial) == 32);

constexpr float kNoSurface = 0.0f;  // clear value of the depth targets; View requires near > 0

std::string GlErrorString(GLenum code) {
  switch (code) {
    case GL_INVALID_ENUM:
      return "GL_INVALID_ENUM";
    case GL_INVALID_VALUE:
      return "GL_INVALID_VALUE";
    case GL_INVALID_OPERATION:
      return "GL_INVALID_OPERATION";
    case GL_INVALID_FRAMEBUFFER_OPERATION:
      return "GL_INVALID_FRAMEBUFFER_OPERATION";
    case GL_OUT_OF_MEMORY:
      return "GL_OUT_OF_MEMORY";
    case GL_STACK_OVERFLOW:
      return "GL_STACK_OVERFLOW";
    case GL_STACK_UNDERFLOW:
      return "GL_STACK_UNDERFLOW";
    default:
      break;
  }
  std::ostringstream out;
  out << "GL error 0x" << std::hex << code;
  return out.str();
}

// Throws RenderError naming `what` if GL recorded an error (all recorded flags are cleared).
void CheckGl(const std::string& what) {
  GLenum first = glGetError();
  if (first == GL_NO_ERROR) return;
  for (int i = 0; i < 16 && glGetError() != GL_NO_ERROR; ++i) {
  }
  throw RenderError(what + ": " + GlErrorString(first));
}

GLuint CompileShader(GLenum type, const char* source, const char* what) {
  const GLuint shader = glCreateShader(type);
  glShaderSource(shader, 1, &source, nullptr);
  glCompileShader(shader);
  GLint ok = GL_FALSE;
  glGetShaderiv(shader, GL_COMPILE_STATUS, &ok);
  if (ok != GL_TRUE) {
    GLint length = 0;
    glGetShaderiv(shader, GL_INFO_LOG_LENGTH, &length);
    std::string log(static_cast<size_t>(std::max(length, 1)), '\0');
    glGetShaderInfoLog(shader, length, nullptr, log.data());
    glDeleteShader(shader);
    throw RenderError(Str("DepthRenderer: compiling the ", what, " failed: ", log.c_str()));
  }
  return shader;
}

GLuint LinkProgram(const std::vector<GLuint>& shaders, const char* what) {
  const GLuint program = glCreateProgram();
  for (GLuint s : shaders) glAttachShader(program, s);
  glLinkProgram(program);
  for (GLuint s : shaders) {
    glDetachShader(program, s);
    glDeleteShader(s);
  }
  GLint ok = GL_FALSE;
  glGetProgramiv(program, GL_LINK_STATUS, &ok);
  if (ok != GL_TRUE) {
    GLint length = 0;
    glGetProgramiv(program, GL_INFO_LOG_LENGTH, &length);
    std::string log(static_cast<size_t>(std::max(length, 1)), '\0');
    glGetProgramInfoLog(program, length, nullptr, log.data());
    glDeleteProgram(program);
    throw RenderError(Str("DepthRenderer: linking the ", what, " failed: ", log.c_str()));
  }
  return program;
}

// See EglContext: eglGetCurrentContext answers for the thread's bound API.
EGLContext CurrentOpenGlContext() {
  if (eglQueryAPI() != EGL_OPENGL_API) eglBindAPI(EGL_OPENGL_API);
  return eglGetCurrentContext();
}

bool SamePose(const Rigid3d& a, const Rigid3d& b) {
  return a.rotation.coeffs() == b.rotation.coeffs() && a.translation == b.translation;
}

void ValidateTrim(double trim_depth_mm) {
  if (!(trim_depth_mm > 0))
    throw InvalidInputError(
        Str("trim_depth_mm: ", trim_depth_mm, " (must be > 0; infinity keeps all)"));
}

// The CPU reference: the same classification as kReduceShaderBody, in double, in image order.
DepthComparison CompareImages(const DepthImage& fixed, const DepthImage& moving, double trim) {
  DepthComparison out;
  for (size_t i = 0; i < fixed.depth_mm.size(); ++i) {
    const float zf = fixed.depth_mm[i], zm = moving.depth_mm[i];
    const bool has_fixed = !std::isnan(zf), has_moving = !std::isnan(zm);
    if (has_fixed && has_moving) {
      const double d = static_cast<double>(zm) - static_cast<double>(zf);
      if (std::abs(d) > trim) {
        ++out.trimmed_count;
      } else {
        out.sum_squared_mm2 += d * d;
        out.sum_difference_mm += d;
        ++out.overlap_count;
      }
    } else if (has_fixed) {
      ++out.fixed_only_count;
    } else if (has_moving) {
      ++out.moving_only_count;
    }
  }
  return out;
}

}  // namespace

const char* ToString(DepthReduction reduction) {
  switch (reduction) {
    case DepthReduction::kAuto:
      return "auto";
    case DepthReduction::kWorkgroupTree:
      return "workgroup tree";
    case DepthReduction::kPerInvocation:
      return "per invocation";
  }
  return "?";
}

void DepthRendererOptions::Validate() const {
  if (reduction != DepthReduction::kAuto && reduction != DepthReduction::kWorkgroupTree &&
      reduction != DepthReduction::kPerInvocation)
    throw InvalidInputError("DepthRendererOptions.reduction: not a known reduction");
  if (fixed_cache_capacity < 1)
    throw InvalidInputError(Str("DepthRendererOptions.fixed_cache_capacity: ", fixed_cache_capacity,
                                " (must be >= 1)"));
}

double DepthComparison::RmsMm() const {
  if (overlap_count == 0) return std::numeric_limits<double>::quiet_NaN();
  return std::sqrt(sum_squared_mm2 / static_cast<double>(overlap_count));
}

struct DepthRenderer::Impl {
  struct GpuMesh {
    GLuint vao = 0, vbo = 0, ibo = 0;
    GLsizei index_count = 0;
    Vec3 origin = Vec3::Zero();  // mesh frame coordinates of the uploaded vertices' zero
  };
  // A fixed surface's depth image for one (mesh, pose, view), kept on the GPU.
  struct FixedEntry {
    uint64_t mesh_id = 0;
    Rigid3d world_from_mesh;
    View view;
    GLuint texture = 0;
    std::optional<DepthImage> cpu;  // read back on first use by CompareReadback
    uint64_t last_used = 0;
  };

  EGLContext context = EGL_NO_CONTEXT;
  DepthRendererOptions options;
  int max_size_px = 0;  // largest image side the GL implementation takes
  GLuint render_program = 0, reduce_program = 0;
  GLint clip_from_local_location = -1, depth_row_location = -1;
  GLint image_size_location = -1, trim_location = -1;
  GLuint fbo = 0, scratch_texture = 0, depth_renderbuffer = 0;
  int target_width = 0, target_height = 0;
  DepthReduction reduction = DepthReduction::kWorkgroupTree;  // never kAuto here
  GLuint partial_buffer = 0;
  std::vector<Partial> partials;  // read-back space for the reduction
  std::map<uint64_t, GpuMesh> meshes;
  uint64_t next_mesh_id = 1;
  std::vector<FixedEntry> cache;
  uint64_t clock = 0;
  int64_t fixed_renders = 0;

  ~Impl() {
    // GL objects can only be deleted with their context current; otherwise they go with it.
    if (context == EGL_NO_CONTEXT || CurrentOpenGlContext() != context) return;
    for (auto& [id, m] : meshes) DeleteMesh(m);
    for (FixedEntry& e : cache) glDeleteTextures(1, &e.texture);
    glDeleteTextures(1, &scratch_texture);
    glDeleteRenderbuffers(1, &depth_renderbuffer);
    glDeleteFramebuffers(1, &fbo);
    glDeleteBuffers(1, &partial_buffer);
    glDeleteProgram(render_program);
    glDeleteProgram(reduce_program);
  }

  static void DeleteMesh(GpuMesh& m) {
    glDeleteVertexArrays(1, &m.vao);
    glDeleteBuffers(1, &m.vbo);
    glDeleteBuffers(1, &m.ibo);
  }

  void CheckCurrent(const char* what) const {
    if (CurrentOpenGlContext() != context)
      throw RenderError(Str("DepthRenderer::", what,
                            ": its EGL context is not current on this thread (use one context "
                            "and renderer per thread, or EglContext::MakeCurrent first)"));
  }

  const GpuMesh& FindMesh(MeshHandle handle, const char* what) const {
    auto it = meshes.find(handle.id);
    if (it == meshes.end())
      throw InvalidInputError(Str("DepthRenderer::", what, ": unknown mesh handle ", handle.id));
    return it->second;
  }

  void CheckViewFits(const View& view) const {
    if (view.width_px > max_size_px || view.height_px > max_size_px)
      throw RenderError(Str("DepthRenderer: a ", view.width_px, " x ", view.height_px,
                            " px view exceeds this GL implementation's maximum of ", max_size_px,
                            " px per side"));
  }

  GLuint NewDepthTexture(int width, int height) {
    GLuint texture = 0;
    glGenTextures(1, &texture);
    glBindTexture(GL_TEXTURE_2D, texture);
    glTexStorage2D(GL_TEXTURE_2D, 1, GL_R32F, width, height);
    // Nearest, no mipmaps: complete for texelFetch, and never filtered.
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
    glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
    glBindTexture(GL_TEXTURE_2D, 0);
    CheckGl(Str("DepthRenderer: allocating a ", width, " x ", height, " R32F texture"));
    return texture;
  }

  // The framebuffer's depth attachment and scratch colour texture have the view's size.
  void EnsureTarget(int width, int height) {
    if (width == target_width && height == target_height) return;
    glDeleteTextures(1, &scratch_texture);
    glDeleteRenderbuffers(1, &depth_renderbuffer);
    scratch_texture = 0;
    depth_renderbuffer = 0;
    target_width = target_height = 0;
    scratch_texture = NewDepthTexture(width, height);
    glGenRenderbuffers(1, &depth_renderbuffer);
    glBindRenderbuffer(GL_RENDERBUFFER, depth_renderbuffer);
    glRenderbufferStorage(GL_RENDERBUFFER, GL_DEPTH_COMPONENT32F, width, height);
    glBindRenderbuffer(GL_RENDERBUFFER, 0);
    glBindFramebuffer(GL_FRAMEBUFFER, fbo);
    glFramebufferRenderbuffer(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_RENDERBUFFER,
                              depth_renderbuffer);
    glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, scratch_texture, 0);
    const GLenum status = glCheckFramebufferStatus(GL_FRAMEBUFFER);
    if (status != GL_FRAMEBUFFER_COMPLETE)
      throw RenderError(Str("DepthRenderer: ", width, " x ", height,
                            " framebuffer is incomplete (status 0x", std::hex, status, ")"));
    CheckGl(Str("DepthRenderer: allocating a ", width, " x ", height, " framebuffer"));
    target_width = width;
    target_height = height;
  }

  // Renders the mesh's eye depth into `color_texture` (of the view's size).
  void Draw(const GpuMesh& mesh,
            const Rigid3d& world_from_mesh,
            const View& view,
            GLuint color_texture) {
    EnsureTarget(view.width_px, view.height_px);
    glBindFramebuffer(GL_FRAMEBUFFER, fbo);
    glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, color_texture, 0);
    glViewport(0, 0, view.width_px, view.height_px);
    // Set here, not once: other code (or another renderer) may share the context. Hidden-surface
    // removal only: the nearest fragment wins, both faces are drawn, nothing is blended.
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDepthMask(GL_TRUE);
    glColorMask(GL_TRUE, GL_TRUE, GL_TRUE, GL_TRUE);
    glDisable(GL_CULL_FACE);
    glDisable(GL_BLEND);
    glDisable(GL_SCISSOR_TEST);
    const GLfloat clear_depth = kNoSurface, one = 1.0f;
    glClearBufferfv(GL_COLOR, 0, &clear_depth);
    glClearBufferfv(GL_DEPTH, 0, &one);

    // view_from_local in double: the mesh's origin is folded in here, not in float vertices.
    const Rigid3d view_from_local = view.view_from_world * world_from_mesh *
                                    Rigid3d(Eigen::Quaterniond::Identity(), mesh.origin);
    const Mat4 view_from_local_m = view_from_local.ToMatrix4();
    const Eigen::Matrix4f clip_from_local = (view.ClipFromView() * view_from_local_m).cast<float>();
    const Eigen::Vector4f depth_row = (-view_from_local_m.row(2)).transpose().cast<float>();
    glUseProgram(render_program);
    glUniformMatrix4fv(clip_from_local_location, 1, GL_FALSE,
                       clip_from_local.data());  // column-major
    glUniform4fv(depth_row_location, 1, depth_row.data());
    if (mesh.index_count > 0) {
      glBindVertexArray(mesh.vao);
      glDrawElements(GL_TRIANGLES, mesh.index_count, GL_UNSIGNED_INT, nullptr);
      glBindVertexArray(0);
    }
    glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_TEXTURE_2D, scratch_texture, 0);
  }

  DepthImage ReadBack(GLuint texture, int width, int height) {
    DepthImage image;
    image.width = width;
    image.height = height;
    image.depth_mm.resize(static_cast<size_t>(width) * height);
    glBindTexture(GL_TEXTURE_2D, texture);
    glPixelStorei(GL_PACK_ALIGNMENT, 4);
    glGetTexImage(GL_TEXTURE_2D, 0, GL_RED, GL_FLOAT, image.depth_mm.data());
    glBindTexture(GL_TEXTURE_2D, 0);
    CheckGl("DepthRenderer: reading a depth image back");
    for (float& d : image.depth_mm)
      if (!(d > kNoSurface)) d = std::numeric_limits<float>::quiet_NaN();
    return image;
  }

  // The cached fixed depth for (mesh, pose, view), rendered on a miss.
  FixedEntry& FixedDepth(MeshHandle handle,
                         const Rigid3d& world_from_mesh,
                         const View& view,
                         bool* from_cache) {
    ++clock;
    for (FixedEntry& e : cache) {
      if (e.mesh_id == handle.id && SamePose(e.world_from_mesh, world_from_mesh) &&
          SameView(e.view, view)) {
        e.last_used = clock;
        *from_cache = true;
        return e;
      }
    }
    *from_cache = false;
    const GpuMesh& mesh = FindMesh(handle, "Compare (fixed)");
    if (static_cast<int>(cache.size()) >= options.fixed_cache_capacity) {
      auto oldest = std::min_element(cache.begin(), cache.end(), [](const auto& a, const auto& b) {
        return a.last_used < b.last_used;
      });
      glDeleteTextures(1, &oldest->texture);
      cache.erase(oldest);
    }
    FixedEntry entry;
    entry.mesh_id = handle.id;
    entry.world_from_mesh = world_from_mesh;
    entry.view = view;
    entry.last_used = clock;
    entry.texture = NewDepthTexture(view.width_px, view.height_px);
    cache.push_back(std::move(entry));
    try {
      Draw(mesh, world_from_mesh, view, cache.back().texture);
    } catch (...) {
      glDeleteTextures(1, &cache.back().texture);
      cache.pop_back();
      throw;
    }
    ++fixed_renders;
    return cache.back();
  }

  DepthComparison ReduceOnGpu(GLuint fixed_texture, const View& view, double trim) {
    const int64_t pixels = static_cast<int64_t>(view.width_px) * view.height_px;
    GLuint groups = 0, num_partials = 0;
    if (reduction == DepthReduction::kWorkgroupTree) {
      const int64_t per_group = int64_t{kTreeLocalSize} * kPixelsPerInvocation;
      groups = static_cast<GLuint>(
          std::clamp<int64_t>((pixels + per_group - 1) / per_group, 1, kMaxTreeGroups));
      num_partials = groups;
    } else {
      // One group per CPU thread llvmpipe runs (it uses one per core by default): each
      // invocation's start-up and final write cost more than its pixels, so fewer is faster.
      const int64_t threads = std::max(1u, std::thread::hardware_concurrency());
      groups = static_cast<GLuint>(std::clamp<int64_t>(
          std::min<int64_t>(threads, (pixels + kFlatLocalSize - 1) / kFlatLocalSize), 1,
          kMaxFlatGroups));
      num_partials = groups * kFlatLocalSize;
    }
    glUseProgram(reduce_program);
    glBindImageTexture(0, fixed_texture, 0, GL_FALSE, 0, GL_READ_ONLY, GL_R32F);
    glBindImageTexture(1, scratch_texture, 0, GL_FALSE, 0, GL_READ_ONLY, GL_R32F);
    glUniform2i(image_size_location, view.width_px, view.height_px);
    glUniform1d(trim_location, trim);
    glBindBufferBase(GL_SHADER_STORAGE_BUFFER, 0, partial_buffer);
    glDispatchCompute(groups, 1, 1);
    glMemoryBarrier(GL_BUFFER_UPDATE_BARRIER_BIT);
    partials.resize(num_partials);
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, partial_buffer);
    glGetBufferSubData(GL_SHADER_STORAGE_BUFFER, 0, num_partials * sizeof(Partial),
                       partials.data());
    glBindBuffer(GL_SHADER_STORAGE_BUFFER, 0);
    glBindImageTexture(0, 0, 0, GL_FALSE, 0, GL_READ_ONLY, GL_R32F);
    glBindImageTexture(1, 0, 0, GL_FALSE, 0, GL_READ_ONLY, GL_R32F);
    CheckGl("DepthRenderer::Compare: reduction");
    DepthComparison out;
    for (const Partial& p : partials) {
      out.sum_squared_mm2 += p.sum_squared;
      out.sum_difference_mm += p.sum_difference;
      out.overlap_count += p.overlap;
      out.trimmed_count += p.trimmed;
      out.fixed_only_count += p.fixed_only;
      out.moving_only_count += p.moving_only;
    }
    return out;
  }
};

DepthRenderer::DepthRenderer(const EglContext& context, const DepthRendererOptions& options) {
  options.Validate();
  if (!context.IsCurrent())
    throw RenderError("DepthRenderer: the EglContext is not current on this thread");
  auto impl = std::make_unique<Impl>();
  impl->context = CurrentOpenGlContext();
  impl->options = options;
  GLint major = 0, minor = 0;
  glGetIntegerv(GL_MAJOR_VERSION, &major);
  glGetIntegerv(GL_MINOR_VERSION, &minor);
  if (major * 10 + minor < 43)
    throw RenderError(Str("DepthRenderer: needs OpenGL 4.3, the context has ", major, ".", minor));

  GLint max_texture = 0, max_renderbuffer = 0, max_viewport[2] = {0, 0};
  glGetIntegerv(GL_MAX_TEXTURE_SIZE, &max_texture);
  glGetIntegerv(GL_MAX_RENDERBUFFER_SIZE, &max_renderbuffer);
  glGetIntegerv(GL_MAX_VIEWPORT_DIMS, max_viewport);
  impl->max_size_px = std::min({max_texture, max_renderbuffer, max_viewport[0], max_viewport[1]});

  impl->render_program = LinkProgram(
      {CompileShader(GL_VERTEX_SHADER, kRenderVertexShader, "depth vertex shader"),
       CompileShader(GL_FRAGMENT_SHADER, kRenderFragmentShader, "depth fragment shader")},
      "depth program");
  impl->clip_from_local_location = glGetUniformLocation(impl->render_program, "clip_from_local");
  impl->depth_row_location = glGetUniformLocation(impl->render_program, "depth_row");
  impl->reduction = options.reduction;
  if (impl->reduction == DepthReduction::kAuto)
    impl->reduction = context.Info().software_renderer ? DepthReduction::kPerInvocation
                                                       : DepthReduction::kWorkgroupTree;
  const bool tree = impl->reduction == DepthReduction::kWorkgroupTree;
  const std::string reduce_source =
      Str("#version 430 core\n#define WORKGROUP_TREE ", tree ? 1 : 0, "\n#define LOCAL_SIZE ",
          tree ? kTreeLocalSize : kFlatLocalSize, "\n", kReduceShaderBody);
  impl->reduce_program = LinkProgram(
      {CompileShader(GL_COMPUTE_SHADER, reduce_source.c_str(), "reduction compute shader")},
      "reduction program");
  impl->image_size_location = glGetUniformLocation(impl->reduce_program, "image_size");
  impl->trim_location = glGetUniformLocation(impl->reduce_program, "trim_depth");

  glGenFramebuffers(1, &impl->fbo);
  glBindFramebuffer(GL_FRAMEBUFFER, impl->fbo);
  const GLenum draw_buffer = GL_COLOR_ATTACHMENT0;
  glDrawBuffers(1, &draw_buffer);
  glGenBuffers(1, &impl->partial_buffer);
  glBindBuffer(GL_SHADER_STORAGE_BUFFER, impl->partial_buffer);
  const size_t max_partials = tree ? kMaxTreeGroups : kMaxFlatGroups * kFlatLocalSize;
  glBufferData(GL_SHADER_STORAGE_BUFFER, static_cast<GLsizeiptr>(max_partials * sizeof(Partial)),
               nullptr, GL_DYNAMIC_READ);
  glBindBuffer(GL_SHADER_STORAGE_BUFFER, 0);
  CheckGl("DepthRenderer: setting up");
  impl_ = std::move(impl);
}

DepthRenderer::~DepthRenderer() = default;
DepthRenderer::DepthRenderer(DepthRenderer&& other) noexcept = default;
DepthRenderer& DepthRenderer::operator=(DepthRenderer&& other) noexcept = default;

MeshHandle DepthRenderer::Upload(const Mesh& mesh) {
  if (!impl_) throw RenderError("DepthRenderer: used after being moved from");
  impl_->CheckCurrent("Upload");
  mesh.Validate("DepthRenderer::Upload mesh");
  Impl::GpuMesh gpu;
  gpu.origin = mesh.vertices.empty() ? Vec3::Zero() : mesh.Bounds().Center();
  std::vector<float> positions;
  positions.reserve(mesh.vertices.size() * 3);
  for (const Vec3& v : mesh.vertices) {
    const Vec3 local = v - gpu.origin;
    positions.insert(positions.end(), {static_cast<float>(local.x()), static_cast<float>(local.y()),
                                       static_cast<float>(local.z())});
  }
  std::vector<uint32_t> indices;
  indices.reserve(mesh.triangles.size() * 3);
  for (const auto& t : mesh.triangles) indices.insert(indices.end(), t.begin(), t.end());
  if (indices.size() > static_cast<size_t>(std::numeric_limits<GLsizei>::max()))
    throw RenderError(
        Str("DepthRenderer::Upload: ", mesh.triangles.size(), " triangles are too many"));
  gpu.index_count = static_cast<GLsizei>(indices.size());

  glGenVertexArrays(1, &gpu.vao);
  glGenBuffers(1, &gpu.vbo);
  glGenBuffers(1, &gpu.ibo);
  glBindVertexArray(gpu.vao);
  glBindBuffer(GL_ARRAY_BUFFER, gpu.vbo);
  glBufferData(GL_ARRAY_BUFFER, static_cast<GLsizeiptr>(positions.size() * sizeof(float)),
               positions.data(), GL_STATIC_DRAW);
  glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 3 * sizeof(float), nullptr);
  glEnableVertexAttribArray(0);
  glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, gpu.ibo);
  glBufferData(GL_ELEMENT_ARRAY_BUFFER, static_cast<GLsizeiptr>(indices.size() * sizeof(uint32_t)),
               indices.data(), GL_STATIC_DRAW);
  glBindVertexArray(0);
  glBindBuffer(GL_ARRAY_BUFFER, 0);
  try {
    CheckGl(Str("DepthRenderer::Upload of ", mesh.NumTriangles(), " triangles"));
  } catch (...) {
    Impl::DeleteMesh(gpu);
    throw;
  }
  const MeshHandle handle{impl_->next_mesh_id++};
  impl_->meshes.emplace(handle.id, gpu);
  return handle;
}

void DepthRenderer::Release(MeshHandle mesh) {
  if (!impl_) throw RenderError("DepthRenderer: used after being moved from");
  impl_->CheckCurrent("Release");
  auto it = impl_->meshes.find(mesh.id);
  if (it == impl_->meshes.end())
    throw InvalidInputError(Str("DepthRenderer::Release: unknown mesh handle ", mesh.id));
  Impl::DeleteMesh(it->second);
  impl_->meshes.erase(it);
  auto& cache = impl_->cache;
  for (auto e = cache.begin(); e != cache.end();) {
    if (e->mesh_id == mesh.id) {
      glDeleteTextures(1, &e->texture);
      e = cache.erase(e);
    } else {
      ++e;
    }
  }
}

size_t DepthRenderer::NumMeshes() const {
  if (!impl_) throw RenderError("DepthRenderer: used after being moved from");
  return impl_->meshes.size();
}

DepthReduction DepthRenderer::Reduction() const {
  if (!impl_) throw RenderError("DepthRenderer: used after being moved from");
  return impl_->reduction;
}

int64_t DepthRenderer::FixedRenderCount() const {
  if (!impl_) throw RenderError("DepthRenderer: used after being moved from");
  return impl_->fixed_renders;
}

DepthImage DepthRenderer::Render(MeshHandle mesh,
                                 const Rigid3d& world_from_mesh,
                                 const View& view) {
  if (!impl_) throw RenderError("DepthRenderer: used after being moved from");
  impl_->CheckCurrent("Render");
  view.Validate();
  impl_->CheckViewFits(view);
  const Impl::GpuMesh& gpu = impl_->FindMesh(mesh, "Render");
  impl_->EnsureTarget(view.width_px, view.height_px);  // (re)allocates the scratch texture
  impl_->Draw(gpu, world_from_mesh, view, impl_->scratch_texture);
  return impl_->ReadBack(impl_->scratch_texture, view.width_px, view.height_px);
}

DepthImage DepthRenderer::Render(const Mesh& mesh, const Rigid3d& world_from_mesh,
                                 const View& view) {
  const MeshHandle handle = Upload(mesh);
  DepthImage image;
  try {
    image = Render(handle, world_from_mesh, view);
  } catch (...) {
    Release(handle);
    throw;
  }
  Release(handle);
  return image;
}

DepthComparison DepthRenderer::Compare(MeshHandle fixed,
                                       const Rigid3d& world_from_fixed,
                                       MeshHandle moving,
                                       const Rigid3d& world_from_moving,
                                       const View& view,
                                       double trim_depth_mm) {
  const Timer timer;
  if (!impl_) throw RenderError("DepthRenderer: used after being moved from");
  impl_->CheckCurrent("Compare");
  view.Validate();
  ValidateTrim(trim_depth_mm);
  impl_->CheckViewFits(view);
  const Impl::GpuMesh& moving_gpu = impl_->FindMesh(moving, "Compare (moving)");
  bool from_cache = false;
  const GLuint fixed_texture =
      impl_->FixedDepth(fixed, world_from_fixed, view, &from_cache).texture;
  impl_->EnsureTarget(view.width_px, view.height_px);
  impl_->Draw(moving_gpu, world_from_moving, view, impl_->scratch_texture);
  DepthComparison out = impl_->ReduceOnGpu(fixed_texture, view, trim_depth_mm);
  out.fixed_from_cache = from_cache;
  out.seconds = timer.Seconds();
  return out;
}

DepthComparison DepthRenderer::CompareReadback(MeshHandle fixed,
                                               const Rigid3d& world_from_fixed,
                                               MeshHandle moving,
                                               const Rigid3d& world_from_moving,
                                               const View& view,
                                               double trim_depth_mm) {
  const Timer timer;
  if (!impl_) throw RenderError("DepthRenderer: used after being moved from");
  impl_->CheckCurrent("CompareReadback");
  view.Validate();
  ValidateTrim(trim_depth_mm);
  impl_->CheckViewFits(view);
  const Impl::GpuMesh& moving_gpu = impl_->FindMesh(moving, "CompareReadback (moving)");
  bool from_cache = false;
  Impl::FixedEntry& entry = impl_->FixedDepth(fixed, world_from_fixed, view, &from_cache);
  if (!entry.cpu) entry.cpu = impl_->ReadBack(entry.texture, view.width_px, view.height_px);
  const DepthImage& fixed_image = *entry.cpu;  // stays valid: nothing below touches the cache
  impl_->EnsureTarget(view.width_px, view.height_px);
  impl_->Draw(moving_gpu, world_from_moving, view, impl_->scratch_texture);
  const DepthImage moving_image =
      impl_->ReadBack(impl_->scratch_texture, view.width_px, view.height_px);
  DepthComparison out = CompareImages(fixed_image, moving_image, trim_depth_mm);
  out.fixed_from_cache = from_cache;
  out.seconds = timer.Seconds();
  return out;
}

}  // namespace lensqc::render
