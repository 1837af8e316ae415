cmake_minimum_required(VERSION 3.25)
project(stereoflow VERSION 0.1.0 DESCRIPTION "Real-time stereo perception of 3D motion" LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

option(STEREOFLOW_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(STEREOFLOW_TSAN "Build with ThreadSanitizer" OFF)
option(STEREOFLOW_BUILD_TESTS "Build the GoogleTest suite" ON)
option(STEREOFLOW_BUILD_BENCH "Build stereoflow-bench (Google Benchmark)" ON)
option(STEREOFLOW_FUZZ "Build libFuzzer targets (needs clang)" OFF)
# Off for a plain `cmake -S . -B build` (a robot's install, a packager's flags, a newer compiler
# must not fail on a warning); scripts/build.sh, hence scripts/test.sh and CI, turn it on.
option(STEREOFLOW_WERROR "Treat the project's warnings as errors (developers and CI)" OFF)

if(STEREOFLOW_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(STEREOFLOW_FUZZ)
  # libFuzzer's coverage instrumentation for all code (clang only), so that the fuzz targets
  # are guided by the product code they call; only the fuzz targets link libFuzzer's main.
  # scripts/build.sh --sanitize builds this way when clang is present: one ASan+UBSan tree
  # serves the test suite and the fuzzers.
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(STEREOFLOW_TSAN)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()
# ctest timeouts of the sanitizer trees are this many times longer: their programs (and the
# daemons the integration tests start) run several times slower.
set(STEREOFLOW_TEST_TIMEOUT_FACTOR 1)
if(STEREOFLOW_SANITIZE OR STEREOFLOW_TSAN)
  set(STEREOFLOW_TEST_TIMEOUT_FACTOR 6)
endif()

find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d video videoio objdetect)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(YAMLCPP REQUIRED IMPORTED_TARGET yaml-cpp)

if(STEREOFLOW_TSAN)
  # Every executable of the TSan build runs OpenCV's parallel_for_ on the calling thread: the TBB
  # pool is not instrumented, and TSan reports each of its hand-offs (tests/tsan/opencv_serial.cpp).
  add_library(stereoflow_tsan_opencv_serial OBJECT tests/tsan/opencv_serial.cpp)
  target_include_directories(stereoflow_tsan_opencv_serial SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  link_libraries("$<$<STREQUAL:$<TARGET_PROPERTY:TYPE>,EXECUTABLE>:stereoflow_tsan_opencv_serial>")
endif()

# No contraction of a*b+c into FMA: the SIMD clones (daemon/core/simd_clones.hpp) include an
# x86-64-v4 one, which has FMA, and must give the same results as the AVX2 and default ones.
add_compile_options($<$<CXX_COMPILER_ID:GNU>:-ffp-contract=off>)

# Warnings apply to the project's own code only; third-party headers come in as SYSTEM.
add_library(stereoflow_warnings INTERFACE)
# -Wrestrict: GCC 12 reports false positives inside libstdc++'s std::string operator+ at -O3
# (GCC bug 105329); it stays a warning, not an error.
target_compile_options(stereoflow_warnings INTERFACE -Wall -Wextra -Wpedantic
  $<$<BOOL:${STEREOFLOW_WERROR}>:-Werror> $<$<CXX_COMPILER_ID:GNU>:-Wno-error=restrict -Wno-restrict>)
# GCC's manual (-fsanitize): "sanitizers tend to increase the rate of false positive warnings,
# most notably those around -Wmaybe-uninitialized"; with ASan, GCC 12 reports them inside
# libstdc++'s <regex> (std::function in _NFA::_M_insert_*). Off for the programs that use
# <regex>, in the sanitizer trees only; the Release build keeps the warning (an error with
# STEREOFLOW_WERROR).
if(STEREOFLOW_SANITIZE OR STEREOFLOW_TSAN)
  function(stereoflow_sanitizer_regex_warnings)
    foreach(_t stereoflow-calibrate service_systemd_unit_test)
      if(TARGET ${_t})
        target_compile_options(${_t} PRIVATE $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
      endif()
    endforeach()
  endfunction()
  cmake_language(DEFER CALL stereoflow_sanitizer_regex_warnings)
endif()

# Every target folder globs its own sources so that adding a stage is adding a file.
function(stereoflow_library name dir)
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/*.cpp)
  if(NOT _srcs)
    # A folder with no stage yet still gets a target so that dependents link.
    set(_srcs ${PROJECT_SOURCE_DIR}/daemon/core/input_error.cpp)
  endif()
  add_library(${name} STATIC ${_srcs})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE stereoflow_warnings)
  set_target_properties(${name} PROPERTIES POSITION_INDEPENDENT_CODE ON)
endfunction()

add_subdirectory(daemon)
if(EXISTS ${PROJECT_SOURCE_DIR}/proto/CMakeLists.txt)
  add_subdirectory(proto)
endif()
if(EXISTS ${PROJECT_SOURCE_DIR}/client/CMakeLists.txt)
  add_subdirectory(client)
endif()
if(EXISTS ${PROJECT_SOURCE_DIR}/systemd/CMakeLists.txt)
  add_subdirectory(systemd)
endif()
if(STEREOFLOW_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
