lensqc_add_test(render_test SOURCES depth_renderer_test.cc egl_context_test.cc view_test.cc LIBS lensqc_render)
