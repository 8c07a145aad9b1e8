lensqc_add_test(qc_test SOURCES check_test.cc lens_accuracy_test.cc samples_test.cc LIBS lensqc_render nlohmann_json::nlohmann_json lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration)
# Issue 13: placement against a fixture, the probe-radius diagnostic and the placement panel.
lensqc_add_test(placement_test SOURCES placement_test.cc
  LIBS lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration lensqc_reports nlohmann_json::nlohmann_json)
