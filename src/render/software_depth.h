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
// Coverage is exact and watertight, decided as GPUs decide it: vertices snapped to 1/65536 px and
// edge functions in 128-bit integers (two triangles sharing an edge get the same value with
// opposite signs, 0 at its ends), and a pixel centre on an edge or vertex belongs to the triangle
// that holds the point displaced by an infinitesimal (e, e^2) (OpenGL's top-left rule, in effect):
// a mesh without gaps or overlaps covers every pixel centre inside it exactly once. The depths
// are interpolated in double with those exact weights from the vertices' exact eye depths and
// stored as float (the GPU path interpolates in float: the two agree to float rounding,
// tests/render). Images up to 16384 x 16384 px; vertices beyond 2^44 px of the image are not
// drawn.
#pragma once

#include "core/mesh.h"
#include "core/rigid3.h"
#include "render/view.h"

namespace lensqc::render {

// The eye depth of `mesh` (placed by world_from_mesh) seen in `view`. Throws InvalidInputError
// for an invalid view or mesh (Mesh::Validate: a triangle naming a vertex the mesh does not have,
// a coordinate not finite) or an image beyond 16384 x 16384 px.
DepthImage RasteriseDepth(const Mesh& mesh, const Rigid3d& world_from_mesh, const View& view);

}  // namespace lensqc::render
