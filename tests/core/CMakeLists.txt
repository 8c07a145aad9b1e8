lensqc_add_test(core_test SOURCES rigid3_test.cc mesh_test.cc LIBS lensqc_core)
