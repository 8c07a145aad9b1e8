# lensqc trend (issue 19). A fixture makes one 60-lens history with a real batch (about a
# minute); the tests read it: capability.csv against an independent computation from the batch's
# summary.csv, trend.html in headless Chromium (skips, exit 77, without chromium), bad input.
set(trend_fixture ${CMAKE_CURRENT_BINARY_DIR}/trend_history)
add_test(NAME trend_history
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/make_history.sh $<TARGET_FILE:lensqc> ${trend_fixture})
set_tests_properties(trend_history PROPERTIES TIMEOUT 1200 COST 80 FIXTURES_SETUP trend_history)
add_test(NAME trend_capability
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/capability_test.sh $<TARGET_FILE:lensqc> ${trend_fixture})
add_test(NAME trend_chromium
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/chromium_test.sh $<TARGET_FILE:lensqc> ${trend_fixture})
add_test(NAME trend_errors
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/errors_test.sh $<TARGET_FILE:lensqc> ${trend_fixture})
set_tests_properties(trend_capability trend_chromium trend_errors PROPERTIES
  TIMEOUT 1200 FIXTURES_REQUIRED trend_history)
set_tests_properties(trend_chromium PROPERTIES SKIP_RETURN_CODE 77)
# Issue 26.4: a first day's history (one lens checked three times, three equal lenses) gives
# charts, not std::bad_alloc. Its own small batch, no fixture.
add_test(NAME trend_first_day
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/first_day_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(trend_first_day PROPERTIES TIMEOUT 600)
# Issue 27.7: trend never writes its input; lensqc history migrate is the migration.
add_test(NAME trend_readonly
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/readonly_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(trend_readonly PROPERTIES TIMEOUT 300)
