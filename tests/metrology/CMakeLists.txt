lensqc_add_test(metrology_test
  SOURCES
    jet_curvature_test.cc
    mesh_io_test.cc
    point_set_io_test.cc
    probe_test.cc
    synthetic_measurement_test.cc
    triangulate_test.cc
  LIBS lensqc_metrology)
