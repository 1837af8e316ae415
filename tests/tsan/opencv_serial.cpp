// Linked into every executable of a ThreadSanitizer build (-DSTEREOFLOW_TSAN=ON, see the top
// CMakeLists.txt); never into a Release or ASan build.
//
// Why: Debian's OpenCV runs cv::parallel_for_ on TBB, which is not built with -fsanitize=thread.
// TSan cannot see the pool's fork and join (TBB hands work over with its own atomics and
// futexes), so it reports every parallel_for_ body against the thread that started it -- e.g. the
// synthetic scene's row loops (PouringScene::Impl::build) and the destruction of the loop's
// std::function -- although the loop returns only after every stripe is done. Those reports are
// not about our code and not suppressible by a library frame (the stacks are ours). With one
// OpenCV thread, parallel_for_ runs each body on the calling thread, so TSan sees every access in
// the program order it happens in, and what it checks is the concurrency we wrote ourselves:
// capture, flow and stereo threads, queues, the control and publisher paths.
// What this gives up: races *inside* one parallel_for_ body between its stripes, which TSan
// could not check with an uninstrumented pool anyway; the serial == parallel tests of the core
// stages (Release build) cover those.
#include <opencv2/core/utility.hpp>

namespace {

struct SerialOpenCv {
  // Runs during static initialisation of the executable, after libopencv_core's own (a shared
  // library is initialised before the program that links it) and before main.
  SerialOpenCv() { cv::setNumThreads(1); }
};
[[maybe_unused]] const SerialOpenCv serial_opencv;

}  // namespace
