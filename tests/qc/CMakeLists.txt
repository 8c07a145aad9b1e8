lensqc_add_test(qc_test SOURCES check_test.cc lens_accuracy_test.cc samples_test.cc LIBS lensqc_render nlohmann_json::nlohmann_json lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration)
# Power at the reference points, the standards' tables (issue 14).
lensqc_add_test(reference_points_test SOURCES reference_points_test.cc standards_test.cc LIBS nlohmann_json::nlohmann_json lensqc_qc lensqc_nurbs)
