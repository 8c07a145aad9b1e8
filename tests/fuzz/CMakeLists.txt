# libFuzzer harnesses for every parser lensqc owns, with small seed corpora in corpus/<name>/.
# LENSQC_BUILD_FUZZERS=ON (clang, scripts/fuzz.sh): each links libFuzzer and fuzzes.
# Otherwise (every ordinary build and CI): each links replay_main.cc and CTest replays its seed
# corpus once, so harnesses and seeds keep compiling and passing.
# The replay driver is compiled once and linked into every harness.
if(NOT LENSQC_BUILD_FUZZERS)
  add_library(lensqc_fuzz_replay STATIC replay_main.cc)
  lensqc_target_options(lensqc_fuzz_replay)
endif()

function(lensqc_add_fuzzer name)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  if(LENSQC_BUILD_FUZZERS)
    add_executable(${name}_fuzzer ${name}_fuzzer.cc)
    target_link_options(${name}_fuzzer PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(${name}_fuzzer ${name}_fuzzer.cc)
    target_link_libraries(${name}_fuzzer PRIVATE lensqc_fuzz_replay)
    add_test(NAME fuzz_corpus_${name}
      COMMAND ${name}_fuzzer ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
    set_tests_properties(fuzz_corpus_${name} PROPERTIES TIMEOUT 600)
  endif()
  target_include_directories(${name}_fuzzer PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(${name}_fuzzer PRIVATE ${ARG_LIBS})
  lensqc_target_options(${name}_fuzzer)
endfunction()

lensqc_add_fuzzer(point_set_xyz LIBS lensqc_metrology)
lensqc_add_fuzzer(point_set_csv LIBS lensqc_metrology)
lensqc_add_fuzzer(point_set_ply LIBS lensqc_metrology)
lensqc_add_fuzzer(manifest LIBS lensqc_qc)
lensqc_add_fuzzer(tolerance LIBS lensqc_qc)
lensqc_add_fuzzer(register_json LIBS lensqc_qc)
lensqc_add_fuzzer(design_step LIBS lensqc_nurbs)
lensqc_add_fuzzer(design_iges LIBS lensqc_nurbs)
lensqc_add_fuzzer(dcs_job LIBS lensqc_qc_lens)
