lensqc_add_test(metrology_test
  SOURCES
    deviation_field_test.cc
    jet_curvature_test.cc
    jet_cgal_test.cc
    mesh_io_test.cc
    point_set_io_test.cc
    probe_test.cc
    synthetic_measurement_test.cc
    triangulate_test.cc
  LIBS lensqc_metrology)
# The one test file with CGAL's jet fitting (the reference the Eigen implementation follows).
set_source_files_properties(jet_cgal_test.cc PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
# issue 30: coverage of a polygon (an edged lens's outline) beside the disc's: its own small
# program, so that it builds without the CGAL test files.
lensqc_add_test(outline_coverage_test SOURCES outline_coverage_test.cc LIBS lensqc_metrology)
