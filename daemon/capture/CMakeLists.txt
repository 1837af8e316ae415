# Frame sources: V4L2 camera (direct ioctls, MJPEG decoded with libturbojpeg), sequence replay
# and the synthetic pouring scene.
pkg_check_modules(TURBOJPEG REQUIRED IMPORTED_TARGET libturbojpeg)

# stereoflow_library() globs relative to the calling directory; this file lives in the folder.
stereoflow_library(stereoflow_capture .)
target_link_libraries(stereoflow_capture PUBLIC stereoflow_sim stereoflow_io stereoflow_core PkgConfig::TURBOJPEG)
