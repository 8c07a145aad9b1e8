lensqc_add_test(qc_test SOURCES check_test.cc lens_accuracy_test.cc samples_test.cc LIBS lensqc_render nlohmann_json::nlohmann_json lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration)
lensqc_add_test(qc_stages_test SOURCES check_stages_test.cc LIBS lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration)
# Form language (issue 15): the correction surface and the form JSON, in their own executable so
# that they build and run without the check's end-to-end cases.
lensqc_add_test(qc_form_test SOURCES correction_test.cc form_json_test.cc
  LIBS lensqc_qc lensqc_nurbs lensqc_metrology nlohmann_json::nlohmann_json)
