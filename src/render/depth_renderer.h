// The depth-buffer registration engine (Labsik, Sturm, Greiner): renders meshes into linear
// eye-depth images and evaluates the functional
//   f = sum over pixels covered by both surfaces of (z_moving - z_fixed)^2
// on the graphics side, without reading whole images back.
//
// How Compare works: the fixed surface is rendered once per (fixed mesh, pose, view) into a float
// texture that stays on the GPU (a small LRU cache, as the paper renders the fixed surface once per
// view); each call renders the moving surface into a second float texture, and a compute shader
// classifies every pixel and sums in double precision (see DepthReduction); only the partial sums
// (at most 128 kB, a few kB on a 2-core llvmpipe, against 1 MB per 512^2 image) are read back and
// added in double. Compare therefore equals CompareReadback (the reference that reads both images
// back and sums on the CPU) to the rounding of double sums.
//
// Depth targets: each render writes the eye depth (-z in the view frame, computed in the vertex
// shader from a double-precision model-view transform and interpolated perspective-correctly) into
// an R32F colour attachment; a GL_DEPTH_COMPONENT32F attachment only does hidden-surface removal.
// Reading eye depth from the colour target avoids the hyperbolic window depth of perspective views
// (whose float precision falls with distance) and any near/far rescaling: the depth keeps float
// precision of its own magnitude (about 4 nm at 50 mm) in both projections. Faces are not culled:
// the nearest surface along each pixel's ray wins.
//
// Precision of coordinates: each mesh is uploaded relative to its bounds centre in float, and that
// origin is folded into the model-view transform in double, so a lens 100 mm (or 10 m) from its
// frame's origin keeps sub-micrometre depths.
//
// Threads: a DepthRenderer belongs to the EglContext that was current when it was built and must
// only be used while that context is current (one context and one renderer per worker thread, see
// egl_context.h); calls on a thread where it is not current throw RenderError. Destroy the renderer
// before its context, on the thread where the context is current (else its GL objects are freed
// only with the context).
#pragma once

#include <cstdint>
#include <limits>
#include <memory>

#include "core/mesh.h"
#include "core/rigid3.h"
#include "render/egl_context.h"
#include "render/view.h"

namespace lensqc::render {

// Opaque name of a mesh uploaded to one DepthRenderer. Ids are never reused.
struct MeshHandle {
  uint64_t id = 0;  // 0: no mesh
  friend bool operator==(const MeshHandle&, const MeshHandle&) = default;
};

// How Compare adds its per-pixel terms up on the GPU; all give the same sums (in double).
enum class DepthReduction {
  kAuto,           // kPerInvocation on a software renderer (llvmpipe), else kWorkgroupTree
  kWorkgroupTree,  // a shared-memory tree per 256-invocation workgroup, one partial per group:
                   // the usual GPU reduction
  kPerInvocation,  // one partial per invocation, one 64-invocation group per CPU core, no
                   // barriers: llvmpipe runs barriers as coroutine switches, and the tree was
                   // 1.2-4x slower there (2 cores, 256^2-1024^2 px)
};
const char* ToString(DepthReduction reduction);

struct DepthRendererOptions {
  // How Compare reduces on the GPU; kAuto chooses by the context's renderer.
  DepthReduction reduction = DepthReduction::kAuto;
  // Fixed depth images kept on the GPU, one per (fixed mesh, pose, view); least recently used
  // goes first. Use at least the number of views a registration compares in each evaluation.
  int fixed_cache_capacity = 8;

  // Throws InvalidInputError naming the field.
  void Validate() const;
};

// The outcome of comparing a moving surface with a fixed one in one view. Depth differences are
// dz = z_moving - z_fixed in mm at each pixel covered by both surfaces.
struct DepthComparison {
  double sum_squared_mm2 = 0.0;    // sum of dz^2 over the overlap (pixels counted below)
  double sum_difference_mm = 0.0;  // sum of dz over the overlap (signed; mean offset = / overlap)
  int64_t overlap_count = 0;       // pixels covered by both with |dz| <= trim_depth_mm
  int64_t trimmed_count = 0;       // pixels covered by both with |dz| > trim_depth_mm (not summed)
  int64_t fixed_only_count = 0;    // pixels covered by the fixed surface alone
  int64_t moving_only_count = 0;   // pixels covered by the moving surface alone
  bool fixed_from_cache = false;   // the fixed depth image was reused rather than rendered
  double seconds = 0.0;            // wall time of the call

  // Root mean square of dz over the overlap; NaN without overlap.
  double RmsMm() const;
};

// Renders depth images and compares them. Move-only; needs a current EglContext (see above).
class DepthRenderer {
 public:
  // Throws RenderError if `context` is not current on the calling thread or GL setup fails
  // (shader compilation, missing GL 4.3 features), InvalidInputError for invalid options.
  explicit DepthRenderer(const EglContext& context, const DepthRendererOptions& options = {});
  ~DepthRenderer();
  DepthRenderer(DepthRenderer&& other) noexcept;
  DepthRenderer& operator=(DepthRenderer&& other) noexcept;
  DepthRenderer(const DepthRenderer&) = delete;
  DepthRenderer& operator=(const DepthRenderer&) = delete;

  // Copies the mesh's vertices (float, relative to its bounds centre) and triangles to the GPU.
  // Throws InvalidInputError for an invalid mesh (Mesh::Validate), RenderError when the GPU
  // cannot hold it. A mesh without triangles is accepted and renders nothing.
  MeshHandle Upload(const Mesh& mesh);
  // Frees the mesh's buffers and the fixed depth images cached for it. Throws InvalidInputError
  // for an unknown handle.
  void Release(MeshHandle mesh);
  // Meshes currently uploaded.
  size_t NumMeshes() const;

  // Renders one mesh and reads the image back: eye depths in mm, NaN where no surface. Throws
  // InvalidInputError for an unknown handle or invalid view, RenderError for GL failures (a view
  // larger than the GL implementation's maximum framebuffer size, out of memory).
  DepthImage Render(MeshHandle mesh, const Rigid3d& world_from_mesh, const View& view);
  // The same for a mesh rendered once: uploaded, rendered and released (also when rendering
  // throws). Throws as Upload and Render do.
  DepthImage Render(const Mesh& mesh, const Rigid3d& world_from_mesh, const View& view);

  // The registration functional for one view, evaluated on the GPU (see the file comment).
  // trim_depth_mm: pixels with |dz| > trim_depth_mm are outliers, counted in trimmed_count and
  // left out of the sums; must be > 0 (infinity keeps all). Throws as Render does.
  DepthComparison Compare(MeshHandle fixed,
                          const Rigid3d& world_from_fixed,
                          MeshHandle moving,
                          const Rigid3d& world_from_moving,
                          const View& view,
                          double trim_depth_mm = std::numeric_limits<double>::infinity());

  // The same result computed by reading both depth images back and summing on the CPU in double
  // (the paper's method; the reference for Compare). The fixed image is read back once per
  // (fixed mesh, pose, view) and cached in main memory beside its GPU copy.
  DepthComparison CompareReadback(MeshHandle fixed,
                                  const Rigid3d& world_from_fixed,
                                  MeshHandle moving,
                                  const Rigid3d& world_from_moving,
                                  const View& view,
                                  double trim_depth_mm = std::numeric_limits<double>::infinity());

  // The reduction Compare uses (never kAuto).
  DepthReduction Reduction() const;
  // Number of times a fixed depth image was rendered for Compare/CompareReadback (cache misses).
  int64_t FixedRenderCount() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace lensqc::render
