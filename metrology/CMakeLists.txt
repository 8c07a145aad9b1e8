# Measured point sets: readers, mesh I/O, probe compensation, triangulation, jet-fitting curvature
# and a synthetic measurement generator. CGAL is confined to triangulate.cc, jet_curvature.cc and
# mesh_io.cc (it is slow to compile); no public header names a CGAL type.
add_library(lensqc_metrology
  deviation_field.cc  # the deviation field, outliers, coverage, statistics, noise
  jet_curvature.cc
  mesh_io.cc
  point_file_settings.cc
  ply_header.cc
  point_set_io.cc
  power_deviation.cc  # surface power against the design by one jet operator
  probe.cc
  range_grid_ply.cc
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

# CGAL's headers are most of the time of its translation units (GCC 12 -O3, the former
# simplify.cc: parsing 43 of 73 s CPU). One precompiled header of the CGAL headers the CGAL files
# use costs about one parse (56 s CPU) and took simplify.cc from 73 to 33 s CPU. ccache cannot
# cache compiles that use a precompiled header without extra sloppiness settings, so the default
# is off when the build already goes through ccache.
if(LENSQC_PRECOMPILED_HEADERS)
  set(lensqc_cgal_sources jet_curvature.cc mesh_io.cc triangulate.cc)
  target_precompile_headers(lensqc_metrology PRIVATE
    <CGAL/Delaunay_triangulation_2.h>
    <CGAL/Exact_predicates_inexact_constructions_kernel.h>
    <CGAL/IO/OBJ.h>
    <CGAL/IO/OFF.h>
    <CGAL/IO/PLY.h>
    <CGAL/IO/STL.h>
    <CGAL/Monge_via_jet_fitting.h>
    <CGAL/Polygon_mesh_processing/orient_polygon_soup.h>
    <CGAL/Polygon_mesh_processing/polygon_soup_to_polygon_mesh.h>
    <CGAL/Polygon_mesh_processing/repair_polygon_soup.h>
    <CGAL/Simple_cartesian.h>
    <CGAL/Triangulation_face_base_with_info_2.h>
    <CGAL/Triangulation_vertex_base_with_info_2.h>)
  get_target_property(lensqc_metrology_sources lensqc_metrology SOURCES)
  foreach(source IN LISTS lensqc_metrology_sources)
    if(NOT source IN_LIST lensqc_cgal_sources)
      set_source_files_properties(${source} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
    endif()
  endforeach()
endif()
