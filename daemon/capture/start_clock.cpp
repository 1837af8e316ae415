#include "daemon/capture/start_clock.hpp"

#include <time.h>

#include <cerrno>

namespace stereoflow {

int64_t monotonic_now_ns() {
  timespec ts{};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);
  return int64_t{ts.tv_sec} * 1'000'000'000 + ts.tv_nsec;
}

void sleep_until_monotonic_ns(int64_t t_ns) {
  if (t_ns <= 0) return;
  const timespec ts{static_cast<time_t>(t_ns / 1'000'000'000),
                    static_cast<long>(t_ns % 1'000'000'000)};
  while (::clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

int64_t StartClock::anchor_ns() {
  std::call_once(once_, [this] { anchor_ns_ = monotonic_now_ns(); });
  return anchor_ns_;
}

}  // namespace stereoflow
