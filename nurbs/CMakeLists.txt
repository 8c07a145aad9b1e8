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
  PRIVATE TKernel TKMath TKG2d TKG3d TKGeomBase TKGeomAlgo TKBRep TKTopAlgo)
lensqc_target_options(lensqc_nurbs)

# The STEP and the IGES translator, each a module loaded (dlopen) on the first translation of its
# format only: linked, their libraries cost every process 25 ms to load, and a STEP read need not
# load IGES's (nurbs/exchange_module.h). design_io.cc looks for the modules beside the executable,
# in its ../lib/lensqc, or in nurbs/ of the build tree the executable lies in; never at a path
# fixed at build time.
foreach(format step iges)
  set(module lensqc_exchange_${format})
  add_library(${module} MODULE exchange_module.cc)
  target_include_directories(${module} PRIVATE ${PROJECT_SOURCE_DIR})
  target_include_directories(${module} SYSTEM PRIVATE ${OpenCASCADE_INCLUDE_DIR})
  target_compile_definitions(${module} PRIVATE LENSQC_VERSION="${PROJECT_VERSION}")
  set_target_properties(${module} PROPERTIES CXX_VISIBILITY_PRESET hidden)
  lensqc_target_options(${module})
  add_dependencies(lensqc_nurbs ${module})
endforeach()
target_compile_definitions(lensqc_exchange_step PRIVATE LENSQC_EXCHANGE_STEP=1)
target_compile_definitions(lensqc_exchange_iges PRIVATE LENSQC_EXCHANGE_STEP=0)
target_link_libraries(lensqc_exchange_step
  PRIVATE TKernel TKMath TKG3d TKBRep TKXSBase TKSTEP TKSTEPBase TKSTEPAttr TKSTEP209)
target_link_libraries(lensqc_exchange_iges PRIVATE TKernel TKMath TKG3d TKBRep TKXSBase TKIGES)
