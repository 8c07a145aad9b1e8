# Measured point sets: readers, mesh I/O, probe compensation, triangulation, jet-fitting curvature
# and a synthetic measurement generator. CGAL is confined to triangulate.cc, jet_curvature.cc and
# mesh_io.cc (it is slow to compile); no public header names a CGAL type.
add_library(lensqc_metrology
  jet_curvature.cc
  mesh_io.cc
  point_set_io.cc
  probe.cc
  range_grid_ply.cc
  simplify.cc
  synthetic_measurement.cc
  triangulate.cc
)
target_include_directories(lensqc_metrology PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(lensqc_metrology
  PUBLIC lensqc_core
  PRIVATE CGAL::CGAL lensqc_nanoflann Eigen3::Eigen Threads::Threads)
# Monge_via_jet_fitting's default SVD traits need CGAL's Eigen support switched on.
target_compile_definitions(lensqc_metrology PRIVATE CGAL_EIGEN3_ENABLED)
lensqc_target_options(lensqc_metrology)
