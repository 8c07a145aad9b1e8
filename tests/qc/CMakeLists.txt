lensqc_add_test(qc_test SOURCES check_test.cc good_lens_test.cc lens_power_check_test.cc curvature_maps_test.cc lens_accuracy_test.cc samples_test.cc tessellation_cache_test.cc LIBS lensqc_render nlohmann_json::nlohmann_json lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration)
# The check's stages alone (no end-to-end check): the stages themselves, the form language
# (issue 15: correction surface, form JSON) and power at the reference points with the standards'
# tables (issue 14), placement against a fixture (issue 13). One executable: each test executable links OpenCASCADE and CGAL again.
lensqc_add_test(qc_unit_test
  SOURCES check_stages_test.cc correction_test.cc figures_test.cc form_json_test.cc reference_points_test.cc
          standards_test.cc placement_test.cc trend_test.cc design_symmetry_test.cc
          deviations_file_test.cc  # issue 31: deviations.ply against deviations.csv
  LIBS lensqc_qc lensqc_nurbs lensqc_metrology lensqc_registration lensqc_reports nlohmann_json::nlohmann_json)
# The options table's round trip through every entry point (the command line's included).
lensqc_add_test(options_test SOURCES options_test.cc LIBS lensqc_cli_commands lensqc_qc nlohmann_json::nlohmann_json)
# issue 29: the lens's back vertex power and prism from both surfaces (qc/lens/lens_power), on
# analytic surfaces only: its own small program, it needs nothing of the check.
lensqc_add_test(lens_power_test SOURCES lens_power_test.cc LIBS lensqc_qc_lens)
# issue 29: the check's lens-power stage alone (the other surface from a file, the thickness's
# source, the made lens's prism under a fixture), the back's errors given as zero.
# It builds a lens solid with OCCT itself (--other-face), so it sees OCCT's headers too.
lensqc_add_test(lens_power_stage_test SOURCES lens_power_stage_test.cc
  LIBS lensqc_qc lensqc_nurbs nlohmann_json::nlohmann_json TKernel TKMath TKG3d TKGeomBase TKBRep
       TKPrim TKBO TKTopAlgo TKXSBase TKSTEP)
target_include_directories(lens_power_stage_test SYSTEM PRIVATE ${OpenCASCADE_INCLUDE_DIR})
# issue 30: the VCA DCS job-file reader and the frame trace as an outline (qc/lens/dcs_job,
# frame_outline): its own small program, it needs nothing of the check.
lensqc_add_test(dcs_job_test SOURCES dcs_job_test.cc LIBS lensqc_qc_lens)
# issue 30: a right and a left lens judged as a pair (qc/plant/pair), known answers.
lensqc_add_test(pair_test SOURCES pair_test.cc LIBS lensqc_qc nlohmann_json::nlohmann_json)
# issue 30 in the check: the job file's options, the edged lens as the judged area, the outline on
# the maps.
lensqc_add_test(job_check_test SOURCES job_check_test.cc
  LIBS lensqc_render nlohmann_json::nlohmann_json lensqc_qc lensqc_nurbs lensqc_metrology)
