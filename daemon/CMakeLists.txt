# Dependencies point inward: tools/service -> capture/io/sim -> core. core knows OpenCV + Eigen only.
stereoflow_library(stereoflow_core core)
target_link_libraries(stereoflow_core PUBLIC ${OpenCV_LIBS} Eigen3::Eigen)
target_include_directories(stereoflow_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

stereoflow_library(stereoflow_io io)
target_link_libraries(stereoflow_io PUBLIC stereoflow_core PkgConfig::YAMLCPP)

stereoflow_library(stereoflow_sim sim)
target_link_libraries(stereoflow_sim PUBLIC stereoflow_core stereoflow_io)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/capture/CMakeLists.txt)
  add_subdirectory(capture)
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/service/CMakeLists.txt)
  add_subdirectory(service)
endif()
add_subdirectory(tools)
