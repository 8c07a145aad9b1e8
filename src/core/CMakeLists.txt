add_library(lensqc_core
  atomic_file.cc
  cache_folder.cc  # the cache folder held to a size budget
  clock.cc
  exact_surface.cc
  log.cc
  mesh.cc
  neighbor_index.cc
  parallel.cc
  power.cc
  process_heap.cc  # the heap set for few page faults (issue 17)
  progress.cc  # the progress line on stderr (issue 31)
  rigid3.cc
  spc.cc  # control charts and capability for `lensqc trend` (issue 19)
  statistics.cc
  text.cc
  verdict.cc  # the verdict type of qc and reports
  # Form language (issue 15): Zernike fit, ISO 10110-5 figures, DCS sag-grid files.
  iso10110_5.cc
  sag_grid.cc
  zernike.cc
)
target_include_directories(lensqc_core PUBLIC ${PROJECT_SOURCE_DIR}/src)
# nanoflann is header-only and stays inside neighbor_index.cc.
target_link_libraries(lensqc_core PUBLIC Eigen3::Eigen Threads::Threads PRIVATE lensqc_nanoflann)
target_compile_definitions(lensqc_core PUBLIC LENSQC_VERSION="${PROJECT_VERSION}")
lensqc_target_options(lensqc_core)
