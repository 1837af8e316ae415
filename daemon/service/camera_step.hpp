// Keeps the two cameras' flow threads in step when both fall behind their cameras.
//
// Each camera's flow thread takes its frames from its own drop-oldest FrameQueue. While both
// keep up they process every frame and every frame pairs. When neither keeps up (an overloaded
// machine, an instrumented build), each would take whatever its queue holds when it gets round
// to it: the two threads run at their own phases, the frames they process are rarely within
// pairing.max_skew_ms of each other, and the pair rate collapses far below the rate of frames
// processed (docs/architecture.md, "When the flow threads fall behind"). CameraStep makes the
// two take their frames in step instead.
//
// A side is *behind* when, coming for its next frame, it finds one already waiting in its
// queue: the camera delivered while it was still processing (a queue that dropped is full, so
// this includes every drop; a starved capture thread that delivers in bursts shows up too).
// Then:
//  - the left, behind, takes its queue's oldest frame and announces it; before, it waits while
//    the right is processing a frame it took behind and has not yet reached this frame's time
//    (so that the right, when it comes back, still finds this frame's partner in its queue);
//  - the right, behind, first drops (counted as queue drops) its oldest frames that no left
//    frame can pair with: older than the left's newest taken frame and more than max_skew from
//    every left frame taken recently. It takes the next one at once if a left frame already
//    taken may pair with it (at most max_skew after the left's newest); if it is newer than
//    that, it waits for the left's next announcement while the left is about to take or is
//    processing a frame it took behind, then takes it.
// So both process one frame per round, at the slower one's pace, and the two frames pair.
// A side that keeps up takes its next frame as it comes, as without the gate, and no side
// waits for one that keeps up, is idle or is down. Every wait ends when the other side comes
// back for its next frame or announces, i.e. within one frame's processing of the other side,
// and the caller's timeout bounds it (the flow loop keeps its heartbeat). Capture is not
// involved: the queues still drop the oldest.
#pragma once

#include <array>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>

#include "daemon/capture/frame_source.hpp"
#include "daemon/service/frame_queue.hpp"

namespace stereoflow {

class CameraStep {
 public:
  static constexpr int kLeft = 0, kRight = 1;
  /// How many of the left's taken frame times the right's drop rule looks at.
  static constexpr size_t kRecentLeft = 8;

  /// Side `side` (kLeft, kRight) is done with its previous frame and takes the next one from
  /// its `queue` into `out`, like FrameQueue::pop: false when nothing came within `timeout`
  /// (an empty queue, the other side still busy, or every waiting frame unpairable: the caller
  /// loops and calls again). After a true return the side counts as processing until its next
  /// take(). `max_skew_ns`: pairing.max_skew (the right's drop rule).
  bool take(int side, FrameQueue& queue, CapturedFrame& out, std::chrono::milliseconds timeout,
            int64_t max_skew_ns, int64_t* arrival_ns = nullptr);

  /// Right frames taken after waiting for or using a left announcement.
  uint64_t followed() const;
  /// Right frames dropped as unpairable (also in that queue's dropped()).
  uint64_t unpairable_dropped() const;

  /// The right's drop rule, on its own: true when a right frame at `t_right_ns` can pair with
  /// no left frame. `recent_left_ns[0..n)` are the times of the left's last taken frames,
  /// oldest first (the last is the newest); `all_known`: they are all the left took. Later
  /// left frames are newer than the newest, so a right frame at or after newest - max_skew may
  /// still pair; one older than the oldest remembered minus max_skew is judged only if
  /// `all_known` (otherwise kept: a forgotten left frame may pair with it).
  static bool unpairable(int64_t t_right_ns, const int64_t* recent_left_ns, size_t n,
                         bool all_known, int64_t max_skew_ns);

 private:
  bool take_left(FrameQueue& q, CapturedFrame& out, std::chrono::milliseconds timeout,
                 int64_t max_skew_ns, int64_t* arrival, std::unique_lock<std::mutex>& lock);
  bool take_right(FrameQueue& q, CapturedFrame& out, std::chrono::milliseconds timeout,
                  int64_t max_skew_ns, int64_t* arrival, std::unique_lock<std::mutex>& lock);
  void note_left(int64_t t_ns);

  mutable std::mutex mu_;
  std::condition_variable cv_;
  bool busy_[2] = {false, false};    // processing a frame (between a true take and the next take)
  bool behind_[2] = {false, false};  // that side was behind at its last take
  bool left_waiting_ = false;        // the left is behind and waits for the right
  bool left_in_step_ = false;        // the left's current frame was taken behind (announced)
  uint64_t pick_gen_ = 0, followed_gen_ = 0;  // left announcements, and the last one the right used
  std::array<int64_t, kRecentLeft> left_t_{};  // ring of the left's taken frame times
  size_t left_head_ = 0, left_n_ = 0;
  uint64_t left_total_ = 0;           // left frames taken
  int64_t right_newest_ = INT64_MIN;  // the right's last taken frame time
  uint64_t followed_ = 0, unpairable_ = 0;
};

}  // namespace stereoflow
