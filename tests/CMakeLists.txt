# One GoogleTest executable per tests/<folder>/<unit>_test.cpp, linked against that folder's
# library. Test data from Debian's opencv-doc and the built tools are passed as definitions so
# tests need no environment.
find_package(GTest REQUIRED)
include(GoogleTest)

set(_lib_core stereoflow_core)
set(_lib_io stereoflow_io)
set(_lib_sim stereoflow_sim)
set(_lib_tools stereoflow_tools)
set(_lib_capture stereoflow_capture)
set(_lib_service stereoflow_service)
set(_lib_client stereoflow_client)
set(_lib_faults stereoflow_service)  # fault injection into the real daemon (tests/faults)

set(STEREOFLOW_OPENCV_DATA_DIR "/usr/share/doc/opencv-doc/examples/data" CACHE PATH "opencv-doc sample data")

file(GLOB _test_dirs LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(_dir ${_test_dirs})
  if(NOT IS_DIRECTORY ${_dir})
    continue()
  endif()
  get_filename_component(_folder ${_dir} NAME)
  set(_lib ${_lib_${_folder}})
  if(NOT _lib OR NOT TARGET ${_lib})
    continue()
  endif()
  file(GLOB _tests CONFIGURE_DEPENDS ${_dir}/*_test.cpp)
  foreach(_src ${_tests})
    get_filename_component(_name ${_src} NAME_WE)
    set(_exe ${_folder}_${_name})
    add_executable(${_exe} ${_src})
    target_link_libraries(${_exe} PRIVATE ${_lib} GTest::gtest GTest::gtest_main GTest::gmock stereoflow_warnings)
    target_include_directories(${_exe} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
    target_compile_definitions(${_exe} PRIVATE
      STEREOFLOW_OPENCV_DATA_DIR="${STEREOFLOW_OPENCV_DATA_DIR}"
      STEREOFLOW_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
      STEREOFLOW_BINARY_DIR="${PROJECT_BINARY_DIR}")
    # Integration tests start the real executables; make sure they are built first.
    if(_folder STREQUAL "tools" OR _folder STREQUAL "service" OR _folder STREQUAL "client" OR _folder STREQUAL "faults")
      get_property(_all_tools DIRECTORY ${PROJECT_SOURCE_DIR}/daemon/tools PROPERTY BUILDSYSTEM_TARGETS)
      foreach(_t ${_all_tools})
        get_target_property(_type ${_t} TYPE)
        if(_type STREQUAL "EXECUTABLE")
          add_dependencies(${_exe} ${_t})
        endif()
      endforeach()
    endif()
    # Tests that start real daemons at 60 FPS measure rates and pairing; on 2 cores they run
    # alone so that another test's load does not starve them.
    set(_serial FALSE)
    if(_folder STREQUAL "service" OR _folder STREQUAL "client" OR _folder STREQUAL "faults")
      set(_serial TRUE)
    endif()
    math(EXPR _timeout "600 * ${STEREOFLOW_TEST_TIMEOUT_FACTOR}")
    # The chaos soak runs 10 minutes (with STEREOFLOW_EXTENDED=1; it skips otherwise).
    if(_name STREQUAL "chaos_soak_test")
      math(EXPR _timeout "1200 * ${STEREOFLOW_TEST_TIMEOUT_FACTOR}")
    endif()
    gtest_discover_tests(${_exe} DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 60
      PROPERTIES LABELS ${_folder} TIMEOUT ${_timeout} RUN_SERIAL ${_serial})
  endforeach()
endforeach()

# The C++ sources are formatted by .clang-format (scripts/check_format.sh; skipped without
# clang-format 14).
add_test(NAME Format.TreeIsClangFormatted COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/check_format.sh)
set_tests_properties(Format.TreeIsClangFormatted PROPERTIES LABELS tools SKIP_RETURN_CODE 77)
