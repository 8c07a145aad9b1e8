lensqc_add_test(reports_test
  SOURCES reports_test.cc zernike_chart_test.cc reference_panel_test.cc
          placement_panel_test.cc trend_charts_test.cc png_test.cc pdf_test.cc
          draw_text_test.cc
  LIBS lensqc_reports opencv_core opencv_imgproc ZLIB::ZLIB)

add_test(NAME report_pdf_text
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/report_pdf_text_test.sh $<TARGET_FILE:lensqc>)
set_tests_properties(report_pdf_text PROPERTIES SKIP_RETURN_CODE 77 TIMEOUT 300)
