# One GoogleTest executable per module; each registers its tests with CTest by name.
add_library(lensqc_test_main STATIC test_main.cc)
target_link_libraries(lensqc_test_main PUBLIC GTest::gtest lensqc_core)
target_include_directories(lensqc_test_main PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

include(GoogleTest)
# Tests are listed when CTest runs (PRE_TEST), not after each link: a build never runs a test
# program (under the sanitizers that start-up alone costs seconds per program).
set(CMAKE_GTEST_DISCOVER_TESTS_DISCOVERY_MODE PRE_TEST)
# One variable only: GoogleTest's discovery splits a property value at ';', so a second variable
# would be dropped. The shared data is found as ../shared/data from
# the working directory, the source root (tests/register/stanford_data.h).
set(lensqc_test_environment "LENSQC_SOURCE_DIR=${PROJECT_SOURCE_DIR}")

# lensqc_add_test(NAME SOURCES... LIBS ... [RENDERER_ONLY gtest-filter])
# RENDERER_ONLY names (a GoogleTest filter, "Suite.*:Other.Test") the tests that only check what
# Mesa's software rasteriser draws; they get the CTest label `renderer`, which the sanitizer run
# leaves out (ctest -LE renderer). Every other test is labelled with the name of its program
# (ctest -L render_test). One label each: discovery splits a property value at ';'.
function(lensqc_add_test name)
  cmake_parse_arguments(ARG "" "RENDERER_ONLY" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE lensqc_test_main ${ARG_LIBS})
  lensqc_target_options(${name} DRIVER)
  set_target_properties(${name} PROPERTIES UNITY_BUILD ${LENSQC_UNITY_TESTS} UNITY_BUILD_BATCH_SIZE 8)
  set(common WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} DISCOVERY_TIMEOUT 60)
  if(ARG_RENDERER_ONLY)
    gtest_discover_tests(${name} ${common} TEST_FILTER "${ARG_RENDERER_ONLY}"
      PROPERTIES ENVIRONMENT "${lensqc_test_environment}" LABELS renderer)
    gtest_discover_tests(${name} ${common} TEST_FILTER "-${ARG_RENDERER_ONLY}"
      PROPERTIES ENVIRONMENT "${lensqc_test_environment}" LABELS ${name})
  else()
    gtest_discover_tests(${name} ${common}
      PROPERTIES ENVIRONMENT "${lensqc_test_environment}" LABELS ${name})
  endif()
endfunction()

# No function over 150 lines in our sources (scripts/long_functions.sh), none allowed.
add_test(NAME long_functions
  COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/long_functions.sh)

foreach(dir core nurbs metrology render registration register reports qc cli batch trend fuzz docs)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
