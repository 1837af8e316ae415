// CLOCK_MONOTONIC helpers and the start instant the two cameras' paced sources share.
#pragma once

#include <cstdint>
#include <mutex>

namespace stereoflow {

/// CLOCK_MONOTONIC now, ns: the clock of V4L2 buffer timestamps and of every t_ns.
int64_t monotonic_now_ns();
/// Sleeps until `t_ns` on CLOCK_MONOTONIC (returns at once when it has passed).
void sleep_until_monotonic_ns(int64_t t_ns);

/// The instant "time zero" of a replay or synthetic run, fixed by whichever of the two
/// sources starts first. Each side's source paces its frames as anchor + (its frame's time -
/// the run's first time), so the left/right skew is the recorded (or scheduled) one however
/// the two threads happen to start. Thread-safe.
class StartClock {
 public:
  /// The anchor, CLOCK_MONOTONIC ns; the first call sets it to now.
  int64_t anchor_ns();

 private:
  std::once_flag once_;
  int64_t anchor_ns_ = 0;
};

}  // namespace stereoflow
