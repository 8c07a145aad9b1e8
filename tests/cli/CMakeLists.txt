# End-to-end tests of the lensqc command line: help, exit codes, one-line errors, outputs.
add_test(NAME cli_end_to_end
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/cli_test.sh $<TARGET_FILE:lensqc> ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
# COST (about the seconds each takes under the sanitizers) makes a fresh tree's CTest, which has
# no timings yet, start the long scripts first, so that they do not run alone at the end.
set_tests_properties(cli_end_to_end PROPERTIES TIMEOUT 1200 COST 80)

# Hostile input: empty, NaN, degenerate, random bytes, broken designs, unreadable and unwritable
# paths, a full disk, unsafe lens ids; each a clear error, bounded in time, nothing half-written.
add_test(NAME cli_hostile_input
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/hostile_input_test.sh $<TARGET_FILE:lensqc> ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(cli_hostile_input PROPERTIES TIMEOUT 1200 COST 400)

# Determinism: same figures and verdict run to run, on one CPU, and for batch --jobs 1 and 2.
add_test(NAME cli_determinism
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/determinism_test.sh $<TARGET_FILE:lensqc> ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(cli_determinism PROPERTIES TIMEOUT 1200 COST 200)

# make-sample's back surfaces, fixture errors and made addition errors, checked end to end.
add_test(NAME cli_make_sample
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/make_sample_test.sh $<TARGET_FILE:lensqc> ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(cli_make_sample PROPERTIES TIMEOUT 600 COST 40)

# The discrimination bench (bench/discrimination) on three lenses: it still runs end to end and
# prints its table (its figures are the bench's, not asserted here).
add_test(NAME discrimination_smoke
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/discrimination_smoke_test.sh $<TARGET_FILE:lensqc> ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(discrimination_smoke PROPERTIES TIMEOUT 600 COST 30)

# issue 31: --deviations-format (deviations.ply), the progress line, --max-memory-mb.
add_test(NAME cli_scan_scale
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/scan_scale_test.sh $<TARGET_FILE:lensqc> ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(cli_scan_scale PROPERTIES TIMEOUT 600 COST 20)
