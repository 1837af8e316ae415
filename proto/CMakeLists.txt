# The wire contract. Generated code is compiled without the project's -Werror (it is not ours).
find_package(Protobuf REQUIRED)

file(GLOB _protos CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/stereoflow/v1/*.proto)
add_library(stereoflow_proto STATIC ${_protos})
protobuf_generate(TARGET stereoflow_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
# Consumers include "stereoflow/v1/flow.pb.h".
target_include_directories(stereoflow_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(stereoflow_proto PUBLIC protobuf::libprotobuf)
set_target_properties(stereoflow_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)

install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/stereoflow DESTINATION share/stereoflow/proto
  FILES_MATCHING PATTERN "*.proto")

# Foxglove's message schemas, for the MCAP export (docs/formats.md, "MCAP export").
file(GLOB _foxglove_protos CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/foxglove/*.proto)
add_library(stereoflow_foxglove_proto STATIC ${_foxglove_protos}
  ${CMAKE_CURRENT_SOURCE_DIR}/descriptor_set.cpp)
protobuf_generate(TARGET stereoflow_foxglove_proto LANGUAGE cpp
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(stereoflow_foxglove_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
# descriptor_set.hpp: message types as FileDescriptorSets (MCAP schemas, Foxglove channels).
target_include_directories(stereoflow_foxglove_proto PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(stereoflow_foxglove_proto PUBLIC stereoflow_proto)
target_link_libraries(stereoflow_foxglove_proto PUBLIC protobuf::libprotobuf)
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/foxglove DESTINATION share/stereoflow/proto
  FILES_MATCHING PATTERN "*.proto")
