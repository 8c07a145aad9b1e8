# Common compile options for every lensqc target.
#   lensqc_target_options(TARGET [DRIVER])
# DRIVER marks a test or benchmark program: under LENSQC_SANITIZE its own sources are not
# instrumented (it still links the sanitizer runtime, and every lensqc library it calls is
# instrumented). Instrumenting GoogleTest's and nlohmann/json's template code doubled the compile
# time of the test programs and checked none of lensqc's code.
function(lensqc_target_options target)
  cmake_parse_arguments(ARG "DRIVER" "" "" ${ARGN})
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic)
  # GCC 12 reports false -Wrestrict positives inside libstdc++'s std::string concatenation at -O2
  # (GCC bug 105329); they are not in our code.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    target_compile_options(${target} PRIVATE -Wno-restrict)
  endif()
  if(LENSQC_SANITIZE AND NOT ARG_DRIVER)
    target_compile_options(${target} PRIVATE ${LENSQC_SANITIZER_COMPILE_OPTIONS})
    # The sanitizers' instrumentation defeats GCC 12's flow analysis: it reports "may be used
    # uninitialized" inside libstdc++ (std::function in <regex>) that a plain build does not.
    # Such warnings stay visible, they just do not fail this build.
    target_compile_options(${target} PRIVATE -Wno-error=maybe-uninitialized)
  endif()
  if(LENSQC_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

# The third-party headers that most of a target's files parse (nlohmann/json alone is about 4 s of
# each file's compile on CI's machine), precompiled once for the target when
# LENSQC_PRECOMPILED_HEADERS is on (off under ccache, which cannot cache such compiles).
function(lensqc_precompile_common_headers target)
  if(LENSQC_PRECOMPILED_HEADERS)
    target_precompile_headers(${target} PRIVATE
      <nlohmann/json.hpp> <Eigen/Dense> <filesystem> <map> <optional> <string> <vector>)
  endif()
endfunction()
