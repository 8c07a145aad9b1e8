# Benchmarks print figures; they are never timed assertions. Each module's benches live in a
# subfolder and are built as ordinary executables (run them by hand or from scripts/bench.sh).
foreach(dir nurbs metrology render registration register qc batch watch discrimination)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
