lensqc_add_test(batch_test SOURCES batch_test.cc index_test.cc history_test.cc
  LIBS lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration lensqc_render lensqc_reports
       nlohmann_json::nlohmann_json SQLite::SQLite3)

# The generated index.html opened in headless Chromium (Debian's chromium package): the table and
# one row per lens must be in the DOM after the page's own script ran, and the filter given in the
# address's fragment must hide the rows it leaves out. Skips (exit 77) without chromium.
add_test(NAME batch_index_chromium
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/index_chromium_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(batch_index_chromium PROPERTIES TIMEOUT 1200 SKIP_RETURN_CODE 77)

# The command line: manifest errors before any lens, a folder layout, skip on rerun, --force.
add_test(NAME batch_cli
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/batch_cli_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(batch_cli PROPERTIES TIMEOUT 1200)

# The station's hot folder (lensqc watch): name mapping, files moved aside, a watch end to end.
lensqc_add_test(watch_test SOURCES watch_test.cc
  LIBS lensqc_qc lensqc_nurbs lensqc_metrology nlohmann_json::nlohmann_json)

# lensqc watch in the background: files one by one (closed, renamed in, held open half-written),
# a burst of 50, bad files moved aside, SIGTERM finishing the lens in progress, a restart.
add_test(NAME watch_cli
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/watch_cli_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(watch_cli PROPERTIES TIMEOUT 1200 COST 80)  # COST: tests/cli/CMakeLists.txt

# Many stations, one history: two batches at once into one database, a station killed halfway and
# restarted, skip by hashes across stations. SQLite on this machine, and a throwaway PostgreSQL
# server (Debian postgresql-15; skips, exit 77, without its binaries; label "postgres" to exclude
# it with ctest -LE postgres), which also checks that a password never shows.
add_test(NAME batch_stations_sqlite
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/stations_test.sh $<TARGET_FILE:lensqc> sqlite)
add_test(NAME batch_stations_postgres
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/stations_test.sh $<TARGET_FILE:lensqc> postgres)
set_tests_properties(batch_stations_sqlite batch_stations_postgres PROPERTIES TIMEOUT 1200
  SKIP_RETURN_CODE 77)
set_tests_properties(batch_stations_postgres PROPERTIES LABELS postgres)

# Issues 27.4b, 27.6: a PostgreSQL server on 127.0.0.1 that accepts and never answers (a python3
# listener): trend ends at the connect timeout, batch ends within seconds of SIGTERM, and a
# password with an '@' never shows.
add_test(NAME batch_history_server
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/history_server_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(batch_history_server PROPERTIES TIMEOUT 300)

# Issue 32: two stations on one new SQLite history, started together (4 tiny lenses each,
# --jobs 1), 20 times: every run checks every lens, one row each, and the chain verifies.
add_test(NAME batch_two_stations_sqlite
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/sqlite_two_stations_test.sh $<TARGET_FILE:lensqc> 20)
set_tests_properties(batch_two_stations_sqlite PROPERTIES TIMEOUT 600)

# Issue 32: lensqc verify DIR and lensqc history verify on a batch's history, files and rows
# changed or deleted behind lensqc's back, a schema 5 history chained at its migration.
add_test(NAME history_verify_cli
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/history_verify_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(history_verify_cli PROPERTIES TIMEOUT 300)

# Issue 32 fault: kill -9 of a batch at a lens's history write, 6 times on one SQLite history, then of watch once:
# the file intact, the chain verifying, the lens re-checked on resume, no row lost or doubled.
add_test(NAME batch_kill_sqlite
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/sqlite_kill_test.sh $<TARGET_FILE:lensqc> 6)
set_tests_properties(batch_kill_sqlite PROPERTIES TIMEOUT 300)

# Issue 32 fault: two lensqc watch stations on one hot folder (12 tiny lenses, a stale claim, a
# claim holder killed -9): every file checked exactly once, one row each, the chain verifying.
add_test(NAME watch_two_stations
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/watch_two_stations_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(watch_two_stations PROPERTIES TIMEOUT 300)

# Issue 32 fault: a full disk while a batch writes its outputs (a file size limit, SIGXFSZ
# ignored: EFBIG in every report's write): no half file, no row naming an output that is not
# there, every lens checked again once the space is back.
add_test(NAME batch_full_disk
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/full_disk_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(batch_full_disk PROPERTIES TIMEOUT 300)
