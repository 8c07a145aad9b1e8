add_library(lensqc_cli_commands STATIC
  args.cc
  batch.cc
  check.cc
  history.cc
  common.cc
  curvature.cc
  design_commands.cc
  make_sample.cc
  pair.cc
  register.cc
  tables.cc
  trend.cc
  watch.cc
)
target_include_directories(lensqc_cli_commands PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(lensqc_cli_commands
  PUBLIC lensqc_core lensqc_nurbs lensqc_metrology lensqc_reports lensqc_qc
         nlohmann_json::nlohmann_json)
lensqc_target_options(lensqc_cli_commands)
lensqc_precompile_common_headers(lensqc_cli_commands)

add_executable(lensqc main.cc large_pages.cc)
target_link_libraries(lensqc PRIVATE lensqc_cli_commands)
lensqc_target_options(lensqc)
