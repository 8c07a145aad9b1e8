# Range-scan registration: range-grid PLY, decimation, depth-buffer scan registration (synthetic
# and, when ../shared/data is present, the Stanford bunny and dragon scans).
lensqc_add_test(register_test
  SOURCES register_test.cc self_registration_test.cc
  LIBS lensqc_registration lensqc_render lensqc_metrology)
target_include_directories(register_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
# The command line on top (links the CLI's command library) and the qc pipeline under it.
lensqc_add_test(register_cli_test
  SOURCES register_cli_test.cc register_scans_test.cc
  LIBS lensqc_cli_commands lensqc_metrology)
target_include_directories(register_cli_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
