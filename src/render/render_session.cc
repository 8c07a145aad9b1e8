#include "render/render_session.h"

#include "core/errors.h"
#include "core/geometry.h"
#include "core/mesh.h"
#include "render/view.h"

namespace lensqc::render {

RenderSession::RenderSession(const EglContextOptions& context,
                             const DepthRendererOptions& renderer)
    : context_(std::make_unique<EglContext>(context)),
      renderer_(std::make_unique<DepthRenderer>(*context_, renderer)) {}

RenderSession::~RenderSession() {
  renderer_.reset();  // GL objects go before their context
  context_.reset();
}

RenderSession::RenderSession(RenderSession&& other) noexcept = default;

RenderSession& RenderSession::operator=(RenderSession&& other) noexcept {
  if (this != &other) {
    renderer_.reset();  // this session's renderer before its context
    context_ = std::move(other.context_);
    renderer_ = std::move(other.renderer_);
  }
  return *this;
}

DepthRenderer& RenderSession::Renderer() {
  if (!renderer_) throw RenderError("RenderSession: moved from");
  return *renderer_;
}

const EglContext& RenderSession::Context() const {
  if (!context_) throw RenderError("RenderSession: moved from");
  return *context_;
}

void RenderSession::WarmUp() {
  Mesh square;
  square.vertices = {Vec3(-1, -1, 0), Vec3(1, -1, 0), Vec3(1, 1, 0.1), Vec3(-1, 1, 0.1)};
  square.triangles = {{0, 1, 2}, {0, 2, 3}};
  Renderer().Render(square, Rigid3d(),
                    OrthographicViewAlong(square.Bounds(), Vec3(0, 0, -1), 32, 0.5));
}

void BackgroundRenderSession::Start(const EglContextOptions& context,
                                    const DepthRendererOptions& renderer) {
  Destroy();
  made_ = std::async(std::launch::async, [context, renderer] {
    Made m;
    LogHold hold;
    try {
      m.session.emplace(context, renderer);
      m.session->WarmUp();
      m.session->Context().ReleaseCurrent();
    } catch (...) {
      m.error = std::current_exception();
      m.session.reset();  // freed here, where its context is still current
    }
    m.log = hold.Take();
    return m;
  });
}

DepthRenderer& BackgroundRenderSession::Take() {
  if (made_.valid()) {
    Receive();
    LogHold::Replay(have_.log);
  }
  if (have_.error) std::rethrow_exception(have_.error);
  if (!have_.session) throw RenderError("BackgroundRenderSession: not started");
  return have_.session->Renderer();
}

void BackgroundRenderSession::Destroy() {
  try {
    if (made_.valid()) Receive();
  } catch (const std::exception&) {
    // It could not be made current here (then its GL objects are freed with the context).
  }
  have_ = Made();
}

void BackgroundRenderSession::Receive() {
  have_ = made_.get();
  if (!have_.error) have_.session->Context().MakeCurrent();
}

}  // namespace lensqc::render
