# Frame sources: V4L2 camera (direct ioctls, MJPEG decoded with libjpeg-turbo's libjpeg API), sequence replay
# and the synthetic pouring scene.
pkg_check_modules(LIBJPEG REQUIRED IMPORTED_TARGET libjpeg)
# The tests encode UVC-style frames with libturbojpeg.
pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)

# stereoflow_library() globs relative to the calling directory; this file lives in the folder.
stereoflow_library(stereoflow_capture .)
target_link_libraries(stereoflow_capture PUBLIC stereoflow_sim stereoflow_io stereoflow_core PkgConfig::LIBJPEG PkgConfig::TURBOJPEG)

# stereoflow-bench (daemon/tools/bench/capture_bench.cpp) measures the MJPEG decoder, so it
# links this library. The bench target is defined after this directory: hence the deferred
# call at the end of the top-level directory.
function(stereoflow_capture_link_bench)
  if(TARGET stereoflow-bench)
    target_link_libraries(stereoflow-bench PRIVATE stereoflow_capture)
  endif()
endfunction()
cmake_language(DEFER DIRECTORY ${PROJECT_SOURCE_DIR} CALL stereoflow_capture_link_bench)
