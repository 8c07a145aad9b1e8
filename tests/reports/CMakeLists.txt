lensqc_add_test(reports_test SOURCES reports_test.cc LIBS lensqc_reports opencv_core opencv_imgcodecs)
# Power at the reference points' report pieces (issue 14).
lensqc_add_test(reference_panel_test SOURCES reference_panel_test.cc LIBS lensqc_reports opencv_core opencv_imgcodecs)
