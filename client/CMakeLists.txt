# The client side: library stereoflow_client (what a planner links), the stereoflowctl CLI, the
# plot/snapshot renderer stereoflow_plot, the example planner and the Python client.
#
# The library is compiled once and packaged twice: a static stereoflow_client for in-tree users
# (the CLI, tests; a process that also links the daemon's libraries then holds one copy of the
# generated protobuf code, which protobuf requires) and a shared libstereoflow_client.so that
# `cmake --install` ships as stereoflow::client, with protobuf and ZeroMQ private inside it.
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

pkg_check_modules(ZMQ REQUIRED IMPORTED_TARGET libzmq)

file(GLOB _client_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
add_library(stereoflow_client_objects OBJECT ${_client_srcs})
target_include_directories(stereoflow_client_objects PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(stereoflow_client_objects PRIVATE stereoflow_proto PkgConfig::ZMQ
  stereoflow_warnings)
set_target_properties(stereoflow_client_objects PROPERTIES POSITION_INDEPENDENT_CODE ON
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)

add_library(stereoflow_client STATIC $<TARGET_OBJECTS:stereoflow_client_objects>)
target_include_directories(stereoflow_client PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(stereoflow_client PUBLIC stereoflow_proto PkgConfig::ZMQ Threads::Threads)

add_library(stereoflow_client_shared SHARED $<TARGET_OBJECTS:stereoflow_client_objects>)
target_include_directories(stereoflow_client_shared PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(stereoflow_client_shared PRIVATE stereoflow_proto PkgConfig::ZMQ
  Threads::Threads)
# The static protobuf code inside stays private: only stereoflow::client symbols are exported.
target_link_options(stereoflow_client_shared PRIVATE -Wl,--exclude-libs,ALL)
set_target_properties(stereoflow_client_shared PROPERTIES
  OUTPUT_NAME stereoflow_client EXPORT_NAME client
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
add_library(stereoflow::client ALIAS stereoflow_client_shared)

install(TARGETS stereoflow_client_shared EXPORT stereoflowTargets COMPONENT client
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/include/stereoflow
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT client FILES_MATCHING PATTERN "*.hpp")
set(_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/stereoflow)
install(EXPORT stereoflowTargets NAMESPACE stereoflow:: DESTINATION ${_cmake_dir} COMPONENT client)
configure_package_config_file(${CMAKE_CURRENT_SOURCE_DIR}/cmake/stereoflowConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/stereoflowConfig.cmake INSTALL_DESTINATION ${_cmake_dir})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/stereoflowConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/stereoflowConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/stereoflowConfigVersion.cmake
  DESTINATION ${_cmake_dir} COMPONENT client)
install(FILES ${CMAKE_CURRENT_SOURCE_DIR}/examples/planner.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/examples/CMakeLists.txt
  DESTINATION ${CMAKE_INSTALL_DATADIR}/stereoflow/examples/planner COMPONENT client)

# Renderers for the Fig. 3 snapshot and the Fig. 4 trajectory plot: OpenCV only, so offline
# tools can link them too.
add_library(stereoflow_plot STATIC ${CMAKE_CURRENT_SOURCE_DIR}/cli/plot_render.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/cli/snapshot_render.cpp ${CMAKE_CURRENT_SOURCE_DIR}/cli/depth_flow_render.cpp)
target_include_directories(stereoflow_plot PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/cli)
target_include_directories(stereoflow_plot SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(stereoflow_plot PUBLIC opencv_core opencv_imgproc opencv_imgcodecs
  PRIVATE stereoflow_warnings)
set_target_properties(stereoflow_plot PROPERTIES POSITION_INDEPENDENT_CODE ON)

find_package(CLI11 CONFIG QUIET)
file(GLOB _ctl_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.cpp)
list(REMOVE_ITEM _ctl_srcs ${CMAKE_CURRENT_SOURCE_DIR}/cli/plot_render.cpp
  ${CMAKE_CURRENT_SOURCE_DIR}/cli/snapshot_render.cpp ${CMAKE_CURRENT_SOURCE_DIR}/cli/depth_flow_render.cpp)
add_executable(stereoflowctl ${_ctl_srcs})
target_link_libraries(stereoflowctl PRIVATE stereoflow_client stereoflow_plot stereoflow_tools
  stereoflow_warnings)
if(TARGET CLI11::CLI11)
  target_link_libraries(stereoflowctl PRIVATE CLI11::CLI11)
endif()
set_target_properties(stereoflowctl PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
install(TARGETS stereoflowctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT client)

# The example planner, built in-tree against the same library it uses installed.
add_executable(stereoflow-example-planner ${CMAKE_CURRENT_SOURCE_DIR}/examples/planner.cpp)
target_link_libraries(stereoflow-example-planner PRIVATE stereoflow_client stereoflow_warnings)
set_target_properties(stereoflow-example-planner PROPERTIES
  RUNTIME_OUTPUT_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})

# Python: the protobuf modules are generated at build time from the same .proto files.
find_package(Protobuf REQUIRED)
file(GLOB _protos CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/proto/stereoflow/v1/*.proto)
set(_py_out ${CMAKE_CURRENT_BINARY_DIR}/python)
set(_py_generated)
foreach(_p ${_protos})
  get_filename_component(_n ${_p} NAME_WE)
  list(APPEND _py_generated ${_py_out}/stereoflow/v1/${_n}_pb2.py)
endforeach()
add_custom_command(OUTPUT ${_py_generated}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${_py_out}
  COMMAND protobuf::protoc --python_out=${_py_out} -I ${PROJECT_SOURCE_DIR}/proto ${_protos}
  DEPENDS ${_protos}
  COMMENT "Generating the Python protobuf modules")
add_custom_target(stereoflow_client_python ALL DEPENDS ${_py_generated})
set(STEREOFLOW_PYTHONPATH ${CMAKE_CURRENT_SOURCE_DIR}/python:${_py_out})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/python/stereoflow_client
  ${CMAKE_CURRENT_SOURCE_DIR}/python/examples
  DESTINATION ${CMAKE_INSTALL_DATADIR}/stereoflow/python COMPONENT python
  PATTERN "__pycache__" EXCLUDE)
install(DIRECTORY ${_py_out}/stereoflow DESTINATION ${CMAKE_INSTALL_DATADIR}/stereoflow/python
  COMPONENT python)

# Debian's python3-zmq/python3-protobuf belong to /usr/bin/python3; prefer it over a python3
# that happens to be first on PATH.
find_program(STEREOFLOW_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(NOT STEREOFLOW_PYTHON3)
  find_program(STEREOFLOW_PYTHON3 NAMES python3)
endif()

# The tests are created by tests/CMakeLists.txt (tests/client/*_test.cpp, linked with
# stereoflow_client), after this directory. A deferred call gives them, once they exist, what
# they drive: the daemon, the CLI, the renderer and the paths; it also adds the Python test.
function(stereoflow_client_wire_tests client_bin pythonpath)
  set(_daemon "")
  if(TARGET stereoflowd)
    set(_daemon $<TARGET_FILE:stereoflowd>)
  endif()
  file(GLOB _tests ${PROJECT_SOURCE_DIR}/tests/client/*_test.cpp)
  foreach(_src ${_tests})
    get_filename_component(_name ${_src} NAME_WE)
    set(_exe client_${_name})
    if(NOT TARGET ${_exe})
      continue()
    endif()
    target_link_libraries(${_exe} PRIVATE stereoflow_plot)
    target_compile_definitions(${_exe} PRIVATE
      STEREOFLOWD_PATH="${_daemon}"
      STEREOFLOWCTL_PATH="$<TARGET_FILE:stereoflowctl>"
      STEREOFLOW_PYTHON3="${STEREOFLOW_PYTHON3}"
      STEREOFLOW_PYTHONPATH="${pythonpath}"
      STEREOFLOW_CMAKE_COMMAND="${CMAKE_COMMAND}"
      STEREOFLOW_CLIENT_BUILD_DIR="${client_bin}")
    add_dependencies(${_exe} stereoflowctl stereoflow_client_shared stereoflow_client_python)
    if(TARGET stereoflowd)
      add_dependencies(${_exe} stereoflowd)
    endif()
  endforeach()
  if(STEREOFLOW_BUILD_TESTS AND STEREOFLOW_PYTHON3 AND TARGET stereoflowd)
    add_test(NAME client_python
      COMMAND ${STEREOFLOW_PYTHON3} ${PROJECT_SOURCE_DIR}/client/python/tests/test_client.py
        --daemon $<TARGET_FILE:stereoflowd>)
    math(EXPR _py_timeout "120 * ${STEREOFLOW_TEST_TIMEOUT_FACTOR}")
    set_tests_properties(client_python PROPERTIES LABELS client TIMEOUT ${_py_timeout}
      ENVIRONMENT "PYTHONPATH=${pythonpath};PYTHONDONTWRITEBYTECODE=1")
    # The package: built and installed offline into a fresh venv, used from there.
    add_test(NAME client_python_package
      COMMAND ${STEREOFLOW_PYTHON3} ${PROJECT_SOURCE_DIR}/client/python/tests/test_package.py
        --daemon $<TARGET_FILE:stereoflowd> --proto-dir ${PROJECT_SOURCE_DIR}/proto)
    # A venv, a wheel build and a daemon: minutes on a loaded 2-core machine.
    math(EXPR _pkg_timeout "300 * ${STEREOFLOW_TEST_TIMEOUT_FACTOR}")
    set_tests_properties(client_python_package PROPERTIES LABELS client TIMEOUT ${_pkg_timeout}
      RUN_SERIAL TRUE ENVIRONMENT "PYTHONPATH=${pythonpath};PYTHONDONTWRITEBYTECODE=1")
  endif()
endfunction()
# Arguments are expanded now (in this directory's scope), the call runs at the end of the top.
cmake_language(EVAL CODE "cmake_language(DEFER DIRECTORY [[${PROJECT_SOURCE_DIR}]] CALL stereoflow_client_wire_tests [[${CMAKE_CURRENT_BINARY_DIR}]] [[${STEREOFLOW_PYTHONPATH}]])")
