# One GoogleTest executable per module; each registers its tests with CTest by name.
add_library(lensqc_test_main STATIC test_main.cc)
target_link_libraries(lensqc_test_main PUBLIC GTest::gtest lensqc_core)
target_include_directories(lensqc_test_main PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

include(GoogleTest)
# lensqc_add_test(NAME SOURCES... LIBS ...)
function(lensqc_add_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE lensqc_test_main ${ARG_LIBS})
  lensqc_target_options(${name})
  gtest_discover_tests(${name}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
    PROPERTIES ENVIRONMENT "LENSQC_SOURCE_DIR=${PROJECT_SOURCE_DIR};LENSQC_SHARED_DATA=${PROJECT_SOURCE_DIR}/../shared/data"
    DISCOVERY_TIMEOUT 60)
endfunction()

foreach(dir core nurbs metrology render registration register reports qc cli batch fuzz)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
