# The discrimination bench (issue 26): false-reject and false-accept rates of lensqc check over a
# generated set of good and bad lenses (figures only, never timed assertions):
#   cmake --build BUILD --target discrimination_bench        (or discrimination.sh by hand)
# CTest runs a three-lens version (discrimination_smoke, tests/cli) so that it keeps working.
add_custom_target(discrimination_bench
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/discrimination.sh $<TARGET_FILE:lensqc>
          ${CMAKE_CURRENT_BINARY_DIR}/discrimination-bench
  DEPENDS lensqc
  USES_TERMINAL
  COMMENT "lensqc check: false reject / false accept over the generated discrimination set")
