# The tests build OCCT shapes themselves (a lens solid), so they see OCCT's headers too.
lensqc_add_test(nurbs_test
  SOURCES design_io_test.cc face_surface_test.cc occt_guard_test.cc sample_designs_test.cc
          sag_grid_design_test.cc
  LIBS lensqc_nurbs TKernel TKMath TKG3d TKGeomBase TKBRep TKPrim TKBO TKTopAlgo
       TKXSBase TKSTEP TKIGES)
target_include_directories(nurbs_test SYSTEM PRIVATE ${OpenCASCADE_INCLUDE_DIR})
