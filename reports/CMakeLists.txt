add_library(lensqc_reports
  colormap.cc
  csv.cc
  draw_text.cc  # report text, with the signs the Hershey font lacks (µ, °)
  index_html.cc
  page.cc
  trend_charts.cc  # lensqc trend: control charts, yield (issue 19)
  png.cc  # PNG files through libpng (not imgcodecs: start-up time, issue 17)
  pdf.cc  # one-page PDF of the report, around its PNG's image data (issue 16)
  zernike_chart.cc  # the form's Zernike bar chart (issue 15)
  reference_panel.cc  # power at the reference points (issue 14)
  lens_power_panel.cc  # the lens's power error maps (issue 29)
  placement_panel.cc  # fixture placement (issue 13)
)
target_include_directories(lensqc_reports PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(lensqc_reports PUBLIC lensqc_core PRIVATE opencv_core opencv_imgproc PNG::PNG)
lensqc_target_options(lensqc_reports)
