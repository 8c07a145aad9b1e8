# The depth renderer on Mesa's software rasteriser. The RENDERER_ONLY tests check the depths and
# counts that the rasteriser and the comparison shaders produce (Mesa's code, not instrumented by
# our sanitizers); the sanitizer run leaves them out. Upload, release, the fixed-depth cache, the
# CPU read-back and lookup, errors, threads and every EglContext test run there too.
lensqc_add_test(render_test
  SOURCES depth_renderer_test.cc egl_context_test.cc render_session_test.cc software_depth_test.cc
          view_test.cc
  LIBS lensqc_render
  RENDERER_ONLY "DepthRendererTest.FlatPlaneHasConstantDepthInBothProjections:DepthRendererTest.TiltedPlaneMatchesAnalyticEyeDepth:DepthRendererTest.SphereCapMatchesAnalyticWithinSag:DepthRendererTest.NearestSurfaceWinsWhateverTheTriangleOrder:DepthRendererTest.IdenticalMeshesCompareToZeroWithFullOverlap:DepthRendererTest.ShiftAlongViewAxisGivesCountTimesShiftSquared:DepthRendererTest.OffsetSquaresGiveExactPartialOverlapCounts:DepthRendererTest.TrimExcludesOutlierPixels:DepthRendererTest.LargeCoordinatesKeepSubMicrometreDepths:SoftwareDepthOnGpu.DrawsWhatTheEglRendererDraws")
