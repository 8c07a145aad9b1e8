# The documentation: its generated tables are the program's, the README stays a front door with
# working links, and every command and option is documented in docs/.
add_test(NAME docs_tables_current
  COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/gen-docs.sh --check $<TARGET_FILE:lensqc>
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
add_test(NAME docs_front_door
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/front_door_test.sh ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
add_test(NAME docs_flags_documented
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/flags_documented_test.sh $<TARGET_FILE:lensqc> ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
add_test(NAME docs_bench_markers
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bench_markers_test.sh ${PROJECT_SOURCE_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(docs_tables_current docs_front_door docs_flags_documented docs_bench_markers
  PROPERTIES TIMEOUT 120)
