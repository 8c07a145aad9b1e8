# Registration benches: evaluations per level and optimiser, time, accuracy against known
# transforms. The closed-form lens surfaces come from the registration tests' fixture header.
add_executable(registration_bench registration_bench.cc)
target_link_libraries(registration_bench PRIVATE lensqc_registration lensqc_render)
target_include_directories(registration_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)
lensqc_target_options(registration_bench DRIVER)
