lensqc_add_test(qc_test SOURCES check_test.cc lens_accuracy_test.cc samples_test.cc LIBS lensqc_render nlohmann_json::nlohmann_json lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration)
# The options table's round trip through every entry point (the command line's included).
lensqc_add_test(options_test SOURCES options_test.cc LIBS lensqc_cli_commands lensqc_qc nlohmann_json::nlohmann_json)
