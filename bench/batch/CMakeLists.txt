# Batch throughput and the end-to-end factory run (figures only, never timed assertions):
#   cmake --build BUILD --target batch_bench      (or run batch_bench.sh by hand, see its header)
add_custom_target(batch_bench
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/batch_bench.sh $<TARGET_FILE:lensqc>
          ${CMAKE_CURRENT_BINARY_DIR}/batch-bench
  DEPENDS lensqc
  USES_TERMINAL
  COMMENT "lensqc batch: throughput (lenses per minute) and a killed and resumed 200-lens run")
