# The daemon: the real-time loop, publisher, control server, config (stereoflow_service), the
# stereoflowd executable and the stereoflow-loadtest tool. Fuzz targets with STEREOFLOW_FUZZ.
pkg_check_modules(LIBZMQ REQUIRED IMPORTED_TARGET libzmq)
pkg_check_modules(LIBSYSTEMD REQUIRED IMPORTED_TARGET libsystemd)
pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)  # the Foxglove camera images

file(GLOB _service_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
file(GLOB _service_mains CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_main.cpp)
list(REMOVE_ITEM _service_srcs ${_service_mains})

add_library(stereoflow_service STATIC ${_service_srcs})
target_include_directories(stereoflow_service PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(stereoflow_service
  PUBLIC stereoflow_capture stereoflow_proto stereoflow_foxglove_proto stereoflow_sim stereoflow_io
         stereoflow_core
         PkgConfig::LIBZMQ PkgConfig::LIBSYSTEMD Threads::Threads
  PRIVATE stereoflow_warnings PkgConfig::TURBOJPEG)
target_compile_definitions(stereoflow_service PUBLIC STEREOFLOW_VERSION="${PROJECT_VERSION}")
# websocketpp's headers are C++17 (C++20 refuses their template-id constructors): the one file
# that includes them is built as C++17 and exposes only a plain interface (ws_transport.hpp).
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/ws_transport.cpp PROPERTIES COMPILE_OPTIONS -std=c++17)
set_target_properties(stereoflow_service PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_executable(stereoflowd ${CMAKE_CURRENT_SOURCE_DIR}/stereoflowd_main.cpp)
target_link_libraries(stereoflowd PRIVATE stereoflow_service stereoflow_warnings)
install(TARGETS stereoflowd RUNTIME DESTINATION bin)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/loadtest_main.cpp)
  add_executable(stereoflow-loadtest ${CMAKE_CURRENT_SOURCE_DIR}/loadtest_main.cpp)
  target_link_libraries(stereoflow-loadtest PRIVATE stereoflow_service stereoflow_warnings)
  install(TARGETS stereoflow-loadtest RUNTIME DESTINATION bin)
endif()

# Integration tests (tests/service) start the real executables: build them first. The tests
# are defined after this directory, hence the deferred call.
function(stereoflow_service_test_deps)
  get_property(_tests DIRECTORY ${PROJECT_SOURCE_DIR}/tests PROPERTY BUILDSYSTEM_TARGETS)
  foreach(_t ${_tests})
    if(_t MATCHES "^(service|client|faults)_")
      add_dependencies(${_t} stereoflowd)
      if(TARGET stereoflow-loadtest)
        add_dependencies(${_t} stereoflow-loadtest)
      endif()
    endif()
  endforeach()
endfunction()
if(STEREOFLOW_BUILD_TESTS)
  cmake_language(DEFER DIRECTORY ${PROJECT_SOURCE_DIR} CALL stereoflow_service_test_deps)
endif()

# libFuzzer targets (clang): the control-request handler and the configuration loader.
if(STEREOFLOW_FUZZ)
  foreach(_fuzz control_request config_loader)
    set(_exe stereoflow-fuzz-${_fuzz})
    string(REPLACE "_" "-" _exe ${_exe})
    add_executable(${_exe} ${PROJECT_SOURCE_DIR}/tests/service/fuzz/fuzz_${_fuzz}.cpp)
    target_link_libraries(${_exe} PRIVATE stereoflow_service)
    target_compile_options(${_exe} PRIVATE -fsanitize=fuzzer,address,undefined)
    target_link_options(${_exe} PRIVATE -fsanitize=fuzzer,address,undefined)
  endforeach()
endif()
