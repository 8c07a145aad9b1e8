# The pipelines on top of every module: the per-lens check (and later the batch runner).
add_library(lensqc_qc
  batch.cc
  station.cc  # the per-lens work of batch and watch
  watch.cc    # the station's hot folder (lensqc watch)
  check.cc
  check_output.cc
  curvature_maps.cc
  check_stages.cc
  verdict_text.cc  # the reason of a verdict in words (the batch index)
  criteria.cc
  options.cc
  history.cc
  history_postgres.cc  # issue 19: many stations writing into one PostgreSQL database
  # Form language (issue 15): the generator's correction grid and the form JSON/columns.
  correction.cc
  form_json.cc
  # Power at the reference points and the lens standards' tables (issue 14).
  reference_points.cc
  standards.cc
  placement.cc  # issue 13: fixture placement and the probe-radius diagnostic
  design_symmetry.cc  # issue 26: motions that carry a design onto itself
  register_scans.cc
  trend.cc  # issue 19: SPC trends and capability from the history
  tessellation_cache.cc  # issue 17: depth-buffer tessellations kept between checks
)
target_include_directories(lensqc_qc PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(lensqc_qc
  PUBLIC lensqc_core lensqc_nurbs lensqc_metrology lensqc_registration lensqc_reports
         nlohmann_json::nlohmann_json
  PRIVATE lensqc_render OpenSSL::Crypto SQLite::SQLite3 PkgConfig::LIBPQ Threads::Threads)
lensqc_target_options(lensqc_qc)
lensqc_precompile_common_headers(lensqc_qc)
