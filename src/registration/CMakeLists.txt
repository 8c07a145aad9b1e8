# Registration of a measurement (points) to a design (ExactSurface): pose parametrisation, NLopt
# optimisers, automatic initial guess, depth-buffer stage (lensqc_render), exact refinement and the
# whole lens pipeline.
add_library(lensqc_registration
  depth_registration.cc
  exact_refinement.cc
  initial_guess.cc
  lens_registration.cc
  optimiser.cc
  pose_params.cc
  scan_registration.cc
)
target_include_directories(lensqc_registration PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(lensqc_registration PUBLIC lensqc_core lensqc_render PRIVATE NLopt::nlopt)
lensqc_target_options(lensqc_registration)
