# Reads, triangulates and jet-fits 1k to 1M raster points on a 70 mm sphere; prints timings.
add_executable(metrology_bench metrology_bench.cc)
target_link_libraries(metrology_bench PRIVATE lensqc_metrology)
# The analytic sphere fixture of the tests is header only.
target_include_directories(metrology_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests)
lensqc_target_options(metrology_bench DRIVER)
