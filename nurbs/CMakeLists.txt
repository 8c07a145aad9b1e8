# OpenCASCADE lives only in this module's .cc files; the public headers expose lensqc, Eigen and std
# types. Debian's OCCT targets carry no include directories, so add them here, as SYSTEM.
add_library(lensqc_nurbs
  complete_spline.cc  # the complete cubic spline of sag grids and sample designs
  design_io.cc
  occt_guard.cc
  face_surface.cc
  sample_designs.cc
  sag_grid_design.cc  # DCS sag grids as designs (issue 15)
)
target_include_directories(lensqc_nurbs PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(lensqc_nurbs SYSTEM PRIVATE ${OpenCASCADE_INCLUDE_DIR})
target_link_libraries(lensqc_nurbs
  PUBLIC lensqc_core
  PRIVATE TKernel TKMath TKG2d TKG3d TKGeomBase TKGeomAlgo TKBRep TKTopAlgo
          TKXSBase TKSTEP TKSTEPBase TKSTEPAttr TKSTEP209 TKIGES)
lensqc_target_options(lensqc_nurbs)
