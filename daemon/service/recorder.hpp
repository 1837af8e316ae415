// The daemon's recorder: every raw frame each camera's flow stage processed, with its capture
// time, and the control requests that took effect, written as a sequence directory
// (docs/formats.md) that `stereoflow-run` replays. Row k of frames.csv holds the k-th recorded
// frame of each camera: the runner pairs frames by time exactly as the daemon does, so the rows
// need not be the live pairs, and each flow stage sees the frames it saw live; pairs.csv holds the
// pairs the daemon formed, which the runner follows (under load they depend on arrival times, which
// the frames do not tell). Writing happens on the
// recorder's own thread behind bounded queues, so the processing threads never wait for the
// disk. Each camera's flow state at its first recorded frame goes to SEQ/state/, so that the
// replay starts where the live flow stages were (their history reaches back before the
// recording: temporal OR, noise model, the still-stream hold's background). Frames that do not fit
// are dropped and counted (a replay of a recording with drops differs from the live run from that
// point on).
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

#include "daemon/core/input_error.hpp"
#include "daemon/core/stereo_calibration.hpp"
#include "daemon/core/stereo_pairer.hpp"
#include "daemon/io/control_script.hpp"

namespace stereoflow {

/// When a recording stops by itself (0: no such limit). The writer checks them after every
/// row and at least every 200 ms; what is queued then is dropped.
struct RecordingLimits {
  double max_seconds = 0;       ///< wall time since start()
  uint64_t max_bytes = 0;       ///< images + frames.csv written
  uint64_t min_free_bytes = 0;  ///< free space (statvfs f_bavail) on the recording's file system
};

class Recorder {
 public:
  using Limits = RecordingLimits;
  struct Stats {
    bool active = false;
    std::filesystem::path dir;
    uint64_t written = 0;  ///< rows (one frame of each camera) on disk
    uint64_t dropped = 0;  ///< frames that did not fit in the queues
    uint64_t bytes = 0;    ///< images + frames.csv rows written
    std::string error;     ///< the writer's failure (a write error: it stopped on it), if any
    std::string stopped;   ///< why it stopped by itself (a limit, or the error), "" otherwise
  };
  /// start() found less free space than Limits::min_free_bytes.
  class NoSpace : public InputError {
   public:
    using InputError::InputError;
  };

  /// `queue_depth` frames per camera are buffered (allocated by the first start(), reused).
  explicit Recorder(size_t queue_depth);
  ~Recorder();
  Recorder(const Recorder&) = delete;
  Recorder& operator=(const Recorder&) = delete;

  /// Creates `dir` (must not exist), writes calib.yaml and, unless `config_text` is empty,
  /// config.yaml (the daemon's configuration file), and starts the writer thread.
  /// `ext` is "png" or "jpg". Throws InputError when already recording or on I/O failure,
  /// NoSpace when the file system has less than `limits.min_free_bytes` free. The recording
  /// stops by itself at a limit or a write error (control.yaml and pairs.csv are written then):
  /// active() turns false and stats().stopped says why.
  void start(const std::filesystem::path& dir, const StereoCalibration& calib,
             const std::string& ext, const std::string& config_text = "",
             const Limits& limits = {});
  /// Writes what is queued (for at most `max_wait`; what is left then is dropped and counted),
  /// then control.yaml; returns the totals. After a recording that stopped by itself, returns
  /// its totals once; otherwise a no-op when not recording.
  Stats stop(std::chrono::milliseconds max_wait = std::chrono::milliseconds(60000));
  bool active() const { return active_.load(std::memory_order_acquire); }
  /// True once after each start(): the loop then records the state in force (ROI, pose).
  bool take_started() { return started_.exchange(false); }

  /// The recording in progress: a number that changes with every start(), 0 when not
  /// recording. A flow thread reads it once per frame, before processing the frame.
  uint64_t recording() const {
    return active_.load(std::memory_order_acquire) ? generation_.load() : 0;
  }
  /// The size of camera `side`'s flow state (FlowMask::state_bytes), so that start() can
  /// allocate and touch its buffer on the requesting thread: page faults on 12+ MB cost the
  /// flow thread over half a second on a loaded machine (measured), a copy into touched memory
  /// a few ms.
  void set_state_size(int side, size_t bytes);
  /// The buffer for camera `side`'s flow state in recording `rec` (FlowMask::save_state into
  /// it, then state_ready()), or nullptr when `rec` is not the recording in progress. Only that
  /// camera's flow thread touches it until state_ready().
  std::vector<uint8_t>* state_buffer(int side, uint64_t rec);
  /// Camera `side`'s flow state, just before the first frame it records for `rec`, is in its
  /// buffer: the writer thread writes it as SEQ/state/<side>.bin, so that the replay continues
  /// from it.
  void state_ready(int side, uint64_t rec);
  /// Queues a frame of camera `side` (0 left, 1 right; copied), in that camera's capture
  /// order, for recording `rec` (recording() read before the frame was processed, so that
  /// the frame follows that camera's state_ready). Never blocks; drops the frame when that
  /// camera's queue is full; ignored when `rec` is not the recording in progress.
  void add_frame(int side, uint64_t rec, const cv::Mat& gray, int64_t t_ns);
  /// Records a request that took effect at frame time e.t_ns.
  void add_control(const ControlEntry& e);
  /// Records how the stereo loop paired a left frame (written as pairs.csv at stop).
  void add_pair(const StereoPairer::Decision& d);
  Stats stats() const;

 private:
  struct Slot {
    cv::Mat gray;
    int64_t t_ns = 0;
  };
  /// The frame ring's memory: one anonymous mapping, populated by the kernel when it is made
  /// (MAP_POPULATE: ~60 ms for 172 MB here, against ~700 ms of page faults touching it page by
  /// page). Every slot's and spare's frame is a header into it.
  struct RingMemory {
    void* data = nullptr;
    size_t bytes = 0;
    RingMemory() = default;
    RingMemory(const RingMemory&) = delete;
    RingMemory& operator=(const RingMemory&) = delete;
    ~RingMemory();
    /// Maps and populates `n` bytes (`n` > 0), unmapping what was there; false on failure.
    bool map(size_t n);
  };
  void run();
  /// The writer's end of a recording that stops by itself: drops what is queued and writes
  /// control.yaml and pairs.csv. mu_ held.
  void stop_by_itself(const std::string& why);
  /// Sorts and writes control.yaml and pairs.csv once per recording. mu_ held.
  void finish();
  /// Which limit is reached now, with `free` bytes free ("" none). mu_ held.
  std::string limit_reached(uint64_t free) const;

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::vector<Slot> slots_[2];
  cv::Mat spare_[2];  // the frame the writer swaps into the slot it takes one from
  RingMemory ring_;
  cv::Size ring_size_;  // the frame size ring_ was made for
  size_t head_[2] = {0, 0}, size_[2] = {0, 0};
  size_t depth_;
  std::atomic<bool> active_{false};
  std::atomic<bool> started_{false};
  std::atomic<uint64_t> generation_{0};
  std::vector<uint8_t> state_[2];  // a camera's flow state, until the writer takes it
  bool state_pending_[2] = {false, false};
  size_t state_size_[2] = {0, 0};
  bool state_busy_[2] = {false, false};  // a flow thread is copying into state_[k]
  bool stopping_ = false;
  bool writer_done_ = false;
  std::atomic<bool> discard_{false};
  std::thread thread_;
  std::filesystem::path dir_;
  std::string ext_;
  StereoCalibration calib_;
  std::vector<ControlEntry> control_;
  std::vector<StereoPairer::Decision> pairs_;
  uint64_t written_ = 0, dropped_ = 0, bytes_ = 0;
  std::string error_, stopped_;
  Limits limits_;
  std::chrono::steady_clock::time_point started_at_;
  bool finished_ = false;           // control.yaml and pairs.csv written
  bool stopped_by_itself_ = false;  // until stop() or start() collects it
};

}  // namespace stereoflow
