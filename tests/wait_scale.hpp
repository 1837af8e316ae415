// How long the integration tests wait before they give up, scaled for slow builds.
//
// STEREOFLOW_TEST_WAIT_SCALE=N (an integer, 1..100; default 1) multiplies the waits of the
// daemon test harnesses (tests/service/daemon_harness.hpp, tests/client/daemon_process.hpp): the
// daemon coming up, a request's reply, the next published message, "eventually" conditions and
// a command's deadline. scripts/test.sh sets it for the sanitizer passes (--sanitize, --tsan),
// where the instrumented daemon starts and runs several times slower. It only lengthens how long
// a test waits for something to happen; it changes no assertion about what the daemon delivers
// (counts, rates as ratios, no drops, no gaps), and the default run (CI) keeps the plain waits.
#pragma once

#include <chrono>
#include <cstdio>
#include <cstdlib>

namespace stereoflow::testing {

inline int wait_scale() {
  static const int scale = [] {
    const char* v = std::getenv("STEREOFLOW_TEST_WAIT_SCALE");
    if (!v || !*v) return 1;
    char* end = nullptr;
    const long n = std::strtol(v, &end, 10);
    if (*end != '\0' || n < 1 || n > 100) {
      std::fprintf(stderr, "STEREOFLOW_TEST_WAIT_SCALE=%s: expected an integer in 1..100\n", v);
      std::abort();
    }
    return static_cast<int>(n);
  }();
  return scale;
}

/// `d` times wait_scale().
template <class Rep, class Period>
std::chrono::duration<Rep, Period> scaled(std::chrono::duration<Rep, Period> d) {
  return d * wait_scale();
}

}  // namespace stereoflow::testing
