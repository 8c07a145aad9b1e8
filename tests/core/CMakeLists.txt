lensqc_add_test(core_test
  SOURCES atomic_file_test.cc cache_folder_test.cc errors_test.cc mesh_test.cc neighbor_index_test.cc parallel_test.cc
          power_test.cc rigid3_test.cc spc_test.cc statistics_test.cc text_clock_test.cc
          iso10110_5_test.cc sag_grid_test.cc zernike_test.cc process_heap_test.cc log_test.cc
  LIBS lensqc_core)
