# Headless depth rendering through EGL and OpenGL 4.3+ (libepoxy). EGL/GL types stay in the .cc
# files: the public headers only need lensqc_core.
add_library(lensqc_render
  depth_renderer.cc
  egl_context.cc
  render_session.cc  # one owner of a context and its renderer (issue 28)
  software_depth.cc  # the lens check's depth images on the CPU (no EGL start)
  view.cc
)
target_include_directories(lensqc_render PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(lensqc_render PUBLIC lensqc_core PRIVATE PkgConfig::EPOXY)
lensqc_target_options(lensqc_render)
