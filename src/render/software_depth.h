// A depth image of a mesh drawn on the CPU, with DepthRenderer::Render's conventions (view.h):
// the eye depth (-z in the view frame) at every pixel centre a triangle covers, the nearest
// surface winning, both faces drawn, NaN where no surface; clipped to [near_mm, far_mm] as
// OpenGL clips; perspective-correct in perspective views.
//
// Why it exists: the lens check renders its design once per level (three images in all) and
// looks the measured points up on the CPU (depth_registration.h), so what it needs of a GPU is
// three draws. Opening an EGL context on Mesa's llvmpipe and compiling its shaders costs about
// 0.1 s of a 2-core machine before the first of them (more than the whole registration of a
// tactile lens), and a hardware driver's start costs as much; this rasteriser draws the finest
// level (about 70 000 triangles at 512^2 px) in a few milliseconds. Registrations that render
// in every evaluation (lensqc register: the GPU's comparison shaders) keep the EGL renderer.
//
// Coverage is exact and watertight: each edge's function is computed in double from the two
// vertices in one canonical order (so two triangles sharing the edge get the same number with
// opposite signs), and a pixel centre on an edge or vertex belongs to the triangle that holds the
// point displaced by an infinitesimal (e, e^2) (OpenGL's top-left rule, in effect): a mesh
// without gaps or overlaps covers every pixel centre inside it exactly once. Depths are
// interpolated in double from the vertices' exact eye depths and stored as float (the GPU path
// interpolates in float: the two agree to float rounding, tests/render).
#pragma once

#include "core/mesh.h"
#include "core/rigid3.h"
#include "render/view.h"

namespace lensqc::render {

// The eye depth of `mesh` (placed by world_from_mesh) seen in `view`. Throws InvalidInputError
// for an invalid view or a triangle naming a vertex the mesh does not have.
DepthImage RasteriseDepth(const Mesh& mesh, const Rigid3d& world_from_mesh, const View& view);

}  // namespace lensqc::render
