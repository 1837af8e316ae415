// One camera's column of a recorded sequence directory, replayed as a live camera would
// deliver it.
#pragma once

#include <atomic>
#include <memory>
#include <string>

#include "daemon/capture/capture_log.hpp"
#include "daemon/capture/frame_source.hpp"
#include "daemon/capture/source_config.hpp"
#include "daemon/capture/start_clock.hpp"
#include "daemon/core/rectification.hpp"  // Side
#include "daemon/io/sequence.hpp"

namespace stereoflow {

/// Replays the `side` column of frames.csv with that camera's own timestamps.
///
/// Pacing (`realtime`): frame i is delivered at anchor + (t_i - t_first), where t_first is the
/// earliest timestamp of either camera and the anchor is shared with the other side through
/// `clock`, so the recorded left/right skew is reproduced. Without `realtime` frames come as
/// fast as next() is called.
///
/// Timestamps: by default the recorded ones, so a replay through the daemon pairs, poses and
/// applies control.yaml exactly as the live run did and reproduces its results; looping adds
/// one sequence span per pass so they keep increasing. `replay_timestamps: monotonic` stamps
/// frames with CLOCK_MONOTONIC at delivery instead (for a replay mixed with live pose input).
class ReplaySource final : public FrameSource {
 public:
  /// Opens and validates the sequence. Throws InputError (file and line) when it is unusable.
  ReplaySource(const SourceConfig& config, Side side, std::shared_ptr<StartClock> clock,
               CaptureLog log = stderr_capture_log());

  bool next(CapturedFrame& out, std::chrono::milliseconds timeout) override;
  SourceState state() const override { return state_.load(); }
  std::string name() const override { return name_; }
  uint64_t dropped() const override { return dropped_.load(); }

  /// Rows of frames.csv, i.e. frames per pass.
  size_t frame_count() const { return sequence_.frames.size(); }
  /// The calibration stored with the sequence.
  const StereoCalibration& calibration() const { return sequence_.calib; }

 private:
  int64_t recorded_t_ns(size_t row) const;
  bool load_current();

  SourceConfig config_;
  Side side_;
  std::shared_ptr<StartClock> clock_;
  CaptureLog log_;
  Sequence sequence_;
  std::string name_;
  int64_t t_first_ns_ = 0;  // earliest timestamp of either camera
  int64_t span_ns_ = 0;     // one pass, for looping
  int64_t index_span_ = 0;  // sequence numbers per pass
  size_t row_ = 0;
  uint64_t pass_ = 0;
  bool loaded_ = false;  // frame `row_` is decoded in loaded_gray_
  cv::Mat loaded_gray_;
  std::atomic<SourceState> state_{SourceState::kStarting};
  std::atomic<uint64_t> dropped_{0};
};

}  // namespace stereoflow
