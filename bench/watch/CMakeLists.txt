# lensqc watch: latency from file to verdict on a warm station, one by one and in a burst
# (figures only, never timed assertions):
#   cmake --build BUILD --target watch_bench     (or run watch_bench.py by hand, see its header)
add_custom_target(watch_bench
  COMMAND python3 ${CMAKE_CURRENT_SOURCE_DIR}/watch_bench.py $<TARGET_FILE:lensqc>
          ${CMAKE_CURRENT_BINARY_DIR}/watch-bench
  DEPENDS lensqc
  USES_TERMINAL
  COMMENT "lensqc watch: file-to-verdict latency of a 2 800-point lens, one by one and a burst of 50")
