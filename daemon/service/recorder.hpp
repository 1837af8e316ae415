// The daemon's recorder: raw frame pairs, their timestamps and the control requests that took
// effect, written as a sequence directory (DESIGN.md) that `stereoflow-run` replays. Writing
// happens on the recorder's own thread behind a bounded queue, so the processing loop never
// waits for the disk; pairs that do not fit are dropped and counted (a replay of a recording
// with drops differs from the live run from that point on).
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <filesystem>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/stereo_calibration.hpp"
#include "daemon/io/control_script.hpp"

namespace stereoflow {

class Recorder {
 public:
  struct Stats {
    bool active = false;
    std::filesystem::path dir;
    uint64_t written = 0;  ///< pairs on disk
    uint64_t dropped = 0;  ///< pairs that did not fit in the queue
    std::string error;     ///< the writer's failure, if it stopped on one
  };

  /// `queue_depth` pairs are buffered (allocated on the first recording, then reused).
  explicit Recorder(size_t queue_depth);
  ~Recorder();
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  /// Creates `dir` (must not exist), writes calib.yaml and starts the writer thread.
  /// `ext` is "png" or "jpg". Throws InputError when already recording or on I/O failure.
  void start(const std::filesystem::path& dir, const StereoCalibration& calib, const std::string& ext);
  /// Writes what is queued (for at most `max_wait`; what is left then is dropped and counted),
  /// then control.yaml; returns the totals. No-op when not recording.
  Stats stop(std::chrono::milliseconds max_wait = std::chrono::milliseconds(60000));
  bool active() const { return active_.load(std::memory_order_acquire); }
  /// True once after each start(): the loop then records the state in force (ROI, pose).
  bool take_started() { return started_.exchange(false); }

  /// Queues a pair (copied). Never blocks; drops the pair when the queue is full.
  void add_pair(const cv::Mat& left, const cv::Mat& right, int64_t t_left_ns, int64_t t_right_ns);
  /// Records a request that took effect at frame time e.t_ns.
  void add_control(const ControlEntry& e);
  Stats stats() const;

 private:
  struct Slot {
    cv::Mat left, right;
    int64_t t_left_ns = 0, t_right_ns = 0;
  };
  void run();

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::vector<Slot> slots_;
  size_t head_ = 0, size_ = 0;
  size_t depth_;
  std::atomic<bool> active_{false};
  std::atomic<bool> started_{false};
  bool stopping_ = false;
  bool writer_done_ = false;
  std::atomic<bool> discard_{false};
  std::thread thread_;
  std::filesystem::path dir_;
  std::string ext_;
  StereoCalibration calib_;
  std::vector<ControlEntry> control_;
  uint64_t written_ = 0, dropped_ = 0;
  std::string error_;
};

}  // namespace stereoflow
