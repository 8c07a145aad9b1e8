lensqc_add_test(reports_test
  SOURCES reports_test.cc zernike_chart_test.cc reference_panel_test.cc
          placement_panel_test.cc trend_charts_test.cc png_test.cc pdf_test.cc
          draw_text_test.cc
  LIBS lensqc_reports opencv_core opencv_imgproc ZLIB::ZLIB)

add_test(NAME report_pdf_text
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/report_pdf_text_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(report_pdf_text PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)

# index.html at 1 400 px in headless Chromium: no sideways scrolling, compact rows (issue 33.5).
# Skips (exit 77) without chromium.
add_test(NAME index_layout_chromium
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/index_layout_chromium_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(index_layout_chromium PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 600)
