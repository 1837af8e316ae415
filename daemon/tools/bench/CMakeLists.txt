# stereoflow-bench: Google Benchmark binary, one benchmark per stage, named after the stage
# (DenseLK, FlowMask, FlowStereo, ...). Every daemon/tools/bench/*_bench.cpp is part of it.
find_package(benchmark REQUIRED)
file(GLOB _bench_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_bench.cpp)
if(_bench_srcs)
  add_executable(stereoflow-bench ${_bench_srcs})
  target_link_libraries(stereoflow-bench PRIVATE stereoflow_tools benchmark::benchmark benchmark::benchmark_main stereoflow_warnings)
  install(TARGETS stereoflow-bench RUNTIME DESTINATION bin)
endif()
