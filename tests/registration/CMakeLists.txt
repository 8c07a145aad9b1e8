lensqc_add_test(registration_test
  SOURCES
    analytic_surfaces_test.cc
    depth_registration_test.cc
    exact_refinement_test.cc
    held_dofs_test.cc
    initial_guess_test.cc
    lens_registration_test.cc
    optimiser_test.cc
    pose_params_test.cc
  LIBS lensqc_registration)
target_include_directories(registration_test PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
