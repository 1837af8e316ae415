// The bounded hand-over from the stereo thread (which pairs the cameras' frames) to the
// depth-flow thread. The stereo thread never waits: when the queue is full the oldest pair is
// dropped and counted, so a slow depth-flow stage cannot slow the pouring path or capture.
#pragma once

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// One rectified stereo pair with what identifies it.
struct RectifiedPair {
  cv::Mat left, right;  ///< rectified CV_8UC1
  int64_t t_left_ns = 0, t_right_ns = 0;
  uint64_t left_sequence = 0, right_sequence = 0;
  int64_t capture_ns = 0;  ///< when the later frame was captured (or arrived), for latency
};

/// A drop-oldest ring of pairs. push() copies the images into a slot's buffers, pop() swaps
/// them with the caller's, so buffers circulate and nothing allocates after the first laps.
class PairQueue {
 public:
  explicit PairQueue(size_t depth);

  /// Never blocks on the consumer. Returns false when the oldest pair was dropped for it.
  bool push(const cv::Mat& left, const cv::Mat& right, const RectifiedPair& meta);
  /// Waits up to `timeout` for a pair; false on timeout or after close().
  bool pop(RectifiedPair& out, std::chrono::milliseconds timeout);
  /// Wakes the consumer; later pops return false.
  void close();
  uint64_t dropped() const;
  size_t depth() const { return slots_.size(); }

 private:
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::vector<RectifiedPair> slots_;
  size_t head_ = 0, size_ = 0;
  uint64_t dropped_ = 0;
  bool closed_ = false;
};

}  // namespace stereoflow
