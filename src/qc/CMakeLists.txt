# The pipelines on top of every module, in three targets by concern, one direction of dependency:
#   lens/  (lensqc_qc_lens)  the lens-level judgement: criteria and verdicts, placement against a
#                            fixture, power at the reference points, the standards' tables, the
#                            design's symmetries;
#   check/ (lensqc_qc_check) the per-lens check pipeline, its options table, its outputs;
#   plant/ (lensqc_qc_plant) the factory around it: batch, station, hot folder, history
#                            (SQLite, PostgreSQL), trend.
# lensqc_qc is all three, for the command line and the tests.
add_library(lensqc_qc_lens
  lens/criteria.cc
  lens/placement.cc         # issue 13: fixture placement and the probe-radius diagnostic
  lens/design_symmetry.cc   # issue 26: motions that carry a design onto itself
  lens/reference_points.cc  # issue 14: power at the reference points
  lens/standards.cc         # the lens standards' tables
  lens/lens_power.cc        # issue 29: the lens's back vertex power and prism from both surfaces
  lens/dcs_job.cc           # issue 30: the VCA DCS job file and its frame trace
  lens/frame_outline.cc     # issue 30: the frame trace as the outline of the edged lens
)
target_include_directories(lensqc_qc_lens PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(lensqc_qc_lens
  PUBLIC lensqc_core lensqc_nurbs lensqc_metrology lensqc_registration lensqc_reports
         nlohmann_json::nlohmann_json)
lensqc_target_options(lensqc_qc_lens)
lensqc_precompile_common_headers(lensqc_qc_lens)

add_library(lensqc_qc_check
  check/check.cc
  check/check_stages.cc
  check/check_output.cc
  check/deviations_file.cc      # issue 31: deviations.csv and the binary deviations.ply
  check/memory_estimate.cc      # issue 31: --max-memory-mb, the memory a point file needs
  check/lens_power_stage.cc     # issue 29: the lens's back vertex power in the check
  check/job_stage.cc            # issue 30: the DCS job file and the edged lens in the check
  check/curvature_maps.cc
  check/verdict_text.cc         # the reason of a verdict in words (the batch index)
  check/options.cc
  check/correction.cc           # issue 15: the generator's correction grid
  check/form_json.cc            # issue 15: the form JSON
  check/figures.cc              # issue 28: the result figures, described once
  check/register_scans.cc
  check/tessellation_cache.cc   # issue 17: depth-buffer tessellations kept between checks
)
target_link_libraries(lensqc_qc_check
  PUBLIC lensqc_qc_lens
  PRIVATE lensqc_render OpenSSL::Crypto Threads::Threads)
lensqc_target_options(lensqc_qc_check)
lensqc_precompile_common_headers(lensqc_qc_check)

add_library(lensqc_qc_plant
  plant/batch.cc
  plant/station.cc          # the per-lens work of batch and watch
  plant/watch.cc            # the station's hot folder (lensqc watch)
  plant/history.cc
  plant/history_postgres.cc # issue 19: many stations writing into one PostgreSQL database
  plant/trend.cc            # issue 19: SPC trends and capability from the history
  plant/pair.cc             # issue 30: a right and a left lens judged as a pair
)
target_link_libraries(lensqc_qc_plant
  PUBLIC lensqc_qc_check
  PRIVATE lensqc_render SQLite::SQLite3 Threads::Threads)
# libpq's headers only: history_postgres.cc opens the library with dlopen on first use.
target_include_directories(lensqc_qc_plant SYSTEM PRIVATE
  $<TARGET_PROPERTY:PkgConfig::LIBPQ,INTERFACE_INCLUDE_DIRECTORIES>)
lensqc_target_options(lensqc_qc_plant)
lensqc_precompile_common_headers(lensqc_qc_plant)

add_library(lensqc_qc INTERFACE)
target_link_libraries(lensqc_qc INTERFACE lensqc_qc_plant lensqc_qc_check lensqc_qc_lens)
