cmake_minimum_required(VERSION 3.25)
project(lensqc VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(LENSQC_WERROR "Treat compiler warnings as errors (on in CI)" OFF)
option(LENSQC_BUILD_TESTS "Build the GoogleTest suite" ON)
option(LENSQC_BUILD_BENCH "Build the benchmarks in bench/" ON)
# AddressSanitizer and UndefinedBehaviorSanitizer on lensqc's own code, their runtime in every
# program (CI's one build: scripts/test.sh).
option(LENSQC_SANITIZE "Build with -fsanitize=address,undefined (no recovery from UB)" OFF)
option(LENSQC_BUILD_FUZZERS "Link tests/fuzz with libFuzzer (clang, scripts/fuzz.sh)" OFF)
# Precompiled third-party headers (metrology/CMakeLists.txt, lensqc_precompile_common_headers):
# on for builds from scratch such as CI's fresh clone, off by default under ccache, which would
# stop caching those files.
if(CMAKE_CXX_COMPILER_LAUNCHER MATCHES "ccache")
  set(lensqc_pch_default OFF)
else()
  set(lensqc_pch_default ON)
endif()
option(LENSQC_PRECOMPILED_HEADERS "Precompile the heavy third-party headers (CGAL, nlohmann/json, Eigen)" ${lensqc_pch_default})

if(LENSQC_SANITIZE)
  # The link option is global, so every program carries the sanitizer runtime; the compile
  # options are applied per target by lensqc_target_options (cmake/LensqcTarget.cmake): all of
  # lensqc's own code is instrumented, test and benchmark drivers are not.
  set(LENSQC_SANITIZER_COMPILE_OPTIONS -fsanitize=address,undefined -fno-omit-frame-pointer
                                       -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
# Test programs compiled as unity builds (each test program's sources in batches of eight, one
# parse of GoogleTest, nlohmann/json and the module headers per batch): on for builds from
# scratch such as CI's fresh clone, off by default under ccache, where a one-file change would
# recompile its whole batch.
option(LENSQC_UNITY_TESTS "Compile each test program's sources as unity batches" ${lensqc_pch_default})
# Only the shared libraries a binary really calls are recorded as its dependencies: some Debian
# -dev packages' link lists name many more, and each one costs start-up time in the loader.
add_link_options(LINKER:--as-needed)

list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(Dependencies)
include(LensqcTarget)

# Module order follows the one direction of dependency:
# core <- render <- registration; core <- nurbs, metrology, reports; all <- qc <- cli.
foreach(module src/core nurbs metrology reports src/render src/registration src/qc src/cli)
  if(EXISTS ${PROJECT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()

if(LENSQC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LENSQC_BUILD_BENCH)
  add_subdirectory(bench)
endif()
