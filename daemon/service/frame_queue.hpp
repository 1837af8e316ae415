// The bounded hand-over from a camera's capture thread to its flow thread. Capture never waits:
// when the queue is full the oldest frame is dropped and counted.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <vector>

#include "daemon/capture/frame_source.hpp"

namespace stereoflow {

/// A drop-oldest ring of frames. Buffers circulate instead of being allocated: push() copies
/// the frame into a slot (sources may reuse their buffer), pop() swaps the slot's image with
/// the caller's, so after the first laps no frame allocates.
class FrameQueue {
 public:
  explicit FrameQueue(size_t depth);

  /// Never blocks on the consumer. Returns false when the oldest frame was dropped for it.
  /// `arrival_ns`: when the daemon received the frame (CLOCK_MONOTONIC), carried along.
  bool push(const CapturedFrame& frame, int64_t arrival_ns = 0);
  /// Waits up to `timeout` for a frame; false on timeout or after close().
  bool pop(CapturedFrame& out, std::chrono::milliseconds timeout, int64_t* arrival_ns = nullptr);
  /// Never waits: drops (and counts) the leading frames for which `skip(t_ns)` is true; then,
  /// if `take(t_ns)` of the next one is true, takes it (kTaken) or else leaves it (kKept);
  /// kEmpty when no frame is left. For a camera that takes only frames the other camera can
  /// pair with (daemon/service/camera_step.hpp).
  enum class FrontPop { kTaken, kKept, kEmpty };
  template <class Skip, class Take>
  FrontPop pop_front_if(Skip&& skip, Take&& take, CapturedFrame& out,
                        int64_t* arrival_ns = nullptr);
  /// The oldest waiting frame's t_ns; false when none waits.
  bool front_time(int64_t& t_ns) const;
  /// Frames waiting.
  size_t pending() const;
  /// Wakes the consumer; later pops return false once the queue is empty.
  void close();
  uint64_t dropped() const;
  size_t depth() const { return slots_.size(); }

 private:
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::vector<CapturedFrame> slots_;
  std::vector<int64_t> arrival_;
  size_t head_ = 0, size_ = 0;
  uint64_t dropped_ = 0;
  bool closed_ = false;

  void take_head(CapturedFrame& out, int64_t* arrival_ns);  // size_ > 0, mu_ held
};

template <class Skip, class Take>
FrameQueue::FrontPop FrameQueue::pop_front_if(Skip&& skip, Take&& take, CapturedFrame& out,
                                              int64_t* arrival_ns) {
  std::lock_guard<std::mutex> lock(mu_);
  while (size_ > 0 && skip(slots_[head_].t_ns)) {
    head_ = (head_ + 1) % slots_.size();
    --size_;
    ++dropped_;
  }
  if (size_ == 0) return FrontPop::kEmpty;
  if (!take(slots_[head_].t_ns)) return FrontPop::kKept;
  take_head(out, arrival_ns);
  return FrontPop::kTaken;
}

}  // namespace stereoflow
