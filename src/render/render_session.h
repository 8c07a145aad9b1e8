// One owner of an EGL context and the depth renderer made in it: what a check, a batch worker, the
// hot folder and `lensqc register` each need to draw, made, handed over and freed in the one
// right order (renderer before context, while the context is current; see depth_renderer.h).
#pragma once

#include <exception>
#include <future>
#include <memory>
#include <optional>
#include <vector>

#include "core/log.h"
#include "render/depth_renderer.h"
#include "render/egl_context.h"

namespace lensqc::render {

// An EGL context and a depth renderer in it. Move-only. Made current on the calling thread; used
// and destroyed on the thread where its context is current (the renderer goes first).
class RenderSession {
 public:
  // Throws InvalidInputError for invalid options, RenderError when no context opens or the
  // renderer cannot be set up in it.
  explicit RenderSession(const EglContextOptions& context = {},
                         const DepthRendererOptions& renderer = {});
  ~RenderSession();
  RenderSession(RenderSession&& other) noexcept;
  RenderSession& operator=(RenderSession&& other) noexcept;
  RenderSession(const RenderSession&) = delete;
  RenderSession& operator=(const RenderSession&) = delete;

  // Throw RenderError on a moved-from session.
  DepthRenderer& Renderer();
  const EglContext& Context() const;

  // One small render, so that the driver compiles its pipeline now (Mesa's llvmpipe compiles the
  // shaders with LLVM at the first draw: 10 ms or more) rather than in the first real one.
  void WarmUp();

 private:
  std::unique_ptr<EglContext> context_;
  std::unique_ptr<DepthRenderer> renderer_;  // declared after the context: destroyed first
};

// A RenderSession made (and warmed up) on a second thread while the caller does other work
// (opening the device and compiling the shaders take a tenth of a second or more on llvmpipe),
// and handed to the caller's thread. GL calls go to the context current on the calling thread,
// so the maker releases the context and Take makes it current here. What the maker logs is held
// and written by Take, in the caller's order: a caller that fails before it needs the renderer
// says only why. Not movable while a maker runs (it is joined by Destroy or the destructor).
class BackgroundRenderSession {
 public:
  BackgroundRenderSession() = default;
  ~BackgroundRenderSession() { Destroy(); }
  BackgroundRenderSession(const BackgroundRenderSession&) = delete;
  BackgroundRenderSession& operator=(const BackgroundRenderSession&) = delete;

  // Starts making the session on a new thread.
  void Start(const EglContextOptions& context = {}, const DepthRendererOptions& renderer = {});
  // The renderer, its context current on this thread, after the maker's log lines; throws the
  // RenderError (or other error) its making threw, RenderError when Start was not called.
  DepthRenderer& Take();
  // Frees the session here (its context made current first, so that the renderer's GL objects go
  // while it is); waits for a maker still running. Also from the destructor.
  void Destroy();

 private:
  struct Made {
    std::optional<RenderSession> session;
    std::exception_ptr error;
    std::vector<LogHold::Line> log;
  };
  void Receive();
  std::future<Made> made_;
  Made have_;
};

}  // namespace lensqc::render
