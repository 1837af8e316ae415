# Offline tools. Shared logic (runner, evaluator, plots) is the stereoflow_tools library so
# that tests drive exactly what the executables run; each <name>_main.cpp is one executable,
# named stereoflow-<name> (underscores become dashes).
file(GLOB _tool_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
file(GLOB _tool_mains CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_main.cpp)
list(REMOVE_ITEM _tool_srcs ${_tool_mains})
if(NOT _tool_srcs)
  set(_tool_srcs ${PROJECT_SOURCE_DIR}/daemon/core/input_error.cpp)
endif()
add_library(stereoflow_tools STATIC ${_tool_srcs})
target_include_directories(stereoflow_tools PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(stereoflow_tools PUBLIC stereoflow_sim stereoflow_io stereoflow_core
  stereoflow_proto stereoflow_foxglove_proto PRIVATE stereoflow_warnings)

foreach(_main ${_tool_mains})
  get_filename_component(_stem ${_main} NAME_WE)
  string(REGEX REPLACE "_main$" "" _stem ${_stem})
  string(REPLACE "_" "-" _stem ${_stem})
  set(_exe stereoflow-${_stem})
  add_executable(${_exe} ${_main})
  target_link_libraries(${_exe} PRIVATE stereoflow_tools stereoflow_warnings)
  install(TARGETS ${_exe} RUNTIME DESTINATION bin)
endforeach()
# stereoflow-eval draws the paper's Fig. 4 with the plot renderer that stereoflowctl uses.
target_link_libraries(stereoflow-eval PRIVATE stereoflow_plot)

if(STEREOFLOW_BUILD_BENCH)
  add_subdirectory(bench)
endif()
