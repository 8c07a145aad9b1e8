# Range-scan registration bench on the Stanford scans (figures only). The pair list and loaders
# come from the register tests' fixture headers. icp_open3d.py is the point-to-plane ICP baseline.
add_executable(register_bench register_bench.cc)
target_link_libraries(register_bench PRIVATE lensqc_registration lensqc_render lensqc_metrology)
target_include_directories(register_bench PRIVATE ${PROJECT_SOURCE_DIR}/tests/register)
lensqc_target_options(register_bench DRIVER)
