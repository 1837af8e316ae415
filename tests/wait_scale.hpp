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
#include <string>

namespace stereoflow::testing {

/// The integer in environment variable `name` (1..100), or `fallback` when it is unset or
/// empty; aborts with a message naming the variable on anything else.
inline int env_scale(const char* name, int fallback) {
  const char* v = std::getenv(name);
  if (!v || !*v) return fallback;
  char* end = nullptr;
  const long n = std::strtol(v, &end, 10);
  if (*end != '\0' || n < 1 || n > 100) {
    std::fprintf(stderr, "%s=%s: expected an integer in 1..100\n", name, v);
    std::abort();
  }
  return static_cast<int>(n);
}

inline int wait_scale() {
  static const int scale = env_scale("STEREOFLOW_TEST_WAIT_SCALE", 1);
  return scale;
}

/// STEREOFLOW_TEST_SLOW_MOTION=K (an integer, 1..100; default wait_scale()): how many times
/// slower the test daemons play the synthetic pouring scene (cameras.*.slow_motion,
/// docs/capture.md). scripts/test.sh sets it for TSan, whose flow stage costs far more than
/// wait_scale() times the Release one (every byte access is instrumented).
inline int slow_motion() {
  static const int k = env_scale("STEREOFLOW_TEST_SLOW_MOTION", wait_scale());
  return k;
}

/// The daemon's synthetic cameras for slow_motion() > 1: the pouring scene in slow motion, so
/// that an instrumented daemon that cannot process 60 pairs/s still gets every frame, with the
/// two cameras in step, at 60 / slow_motion() frames/s. Without it both cameras drop frames
/// independently (source and queue), the frames left rarely pair within pairing.max_skew_ms,
/// and "the next pair" may take minutes. The images, the pairs and every per-frame result are
/// those of real time. Empty in the default run. Only for the pouring scenes (a test that sets
/// `cameras` itself keeps its own).
inline std::string slow_cameras_yaml() {
  if (slow_motion() <= 1) return {};
  const std::string k = std::to_string(slow_motion());
  return "cameras:\n  left: {slow_motion: " + k + "}\n  right: {slow_motion: " + k + "}\n";
}

/// `d` times wait_scale().
template <class Rep, class Period>
std::chrono::duration<Rep, Period> scaled(std::chrono::duration<Rep, Period> d) {
  return d * wait_scale();
}

}  // namespace stereoflow::testing
