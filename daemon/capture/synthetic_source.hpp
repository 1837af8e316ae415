// A synthetic scene as a live camera, paced against CLOCK_MONOTONIC: the pouring scene at its
// 60 FPS (the daemon's default source, so a fresh install shows something real without
// cameras), or the walking-people scene of the depth-flow pipeline (scenario "walking" /
// "walking_static") at the configured size and rate.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "daemon/capture/frame_source.hpp"
#include "daemon/capture/source_config.hpp"
#include "daemon/capture/start_clock.hpp"
#include "daemon/sim/pouring_scene.hpp"
#include "daemon/sim/walking_scene.hpp"

namespace stereoflow {

/// One camera of the pouring scene. Each side owns its own PouringScene built from the same
/// scenario and seed (rendering is deterministic, so the two instances agree and need no
/// locking). Frame i is due at anchor + (scene.capture_time_ns(side, i) - first capture
/// time), which carries the scene's per-camera offset and jitter; its timestamp is that due
/// time. Frames continue past the scenario's end (the scene loops its script) with the index
/// increasing. A consumer that falls behind by more than `kMaxLagFrames` loses the oldest
/// frames, counted in dropped(), as a camera with a few buffers would. With `slow_motion` k > 1,
/// frame i is due (k - 1) * i frame periods later: the same frames, offsets and jitter, at 1/k
/// of the rate.
///
/// Walking scenarios: one WalkingScene per side, both cameras synchronized at the configured
/// fps and size (cameras.*.width/height/fps). The robot and the people move along straight
/// paths that would leave the room, so the scene plays its frames 0..N forwards and backwards
/// (N = kWalkingCycleS * fps; a ping-pong: the motion reverses, it never jumps) while the
/// timestamps keep increasing. Ray casting a frame costs ~100 ms at 320x240, so each scene
/// frame is rendered once and kept (N + 1 images): the first cycle runs slow (frames are
/// dropped and counted), after that the source costs nothing but the copy.
class SyntheticSource final : public FrameSource {
 public:
  static constexpr int kMaxLagFrames = 4;
  static constexpr double kWalkingCycleS = 6.0;

  /// Builds the scene (about 0.2 s). Throws InputError for an unknown scenario.
  SyntheticSource(const SourceConfig& config, Side side, std::shared_ptr<StartClock> clock);

  bool next(CapturedFrame& out, std::chrono::milliseconds timeout) override;
  SourceState state() const override { return state_.load(); }
  std::string name() const override { return name_; }
  uint64_t dropped() const override { return dropped_.load(); }

  /// The scene's true calibration (what a calibrated rig would load).
  const StereoCalibration& calibration() const { return calibration_; }
  /// The walking scene (null for a pouring scenario).
  const WalkingScene* walking_scene() const { return walking_.get(); }
  /// The walking scene's frame index shown as source frame `frame` (the ping-pong).
  int walking_index(int64_t frame) const;

  /// When a frame due at `due_ns` is rendered: twice the longest of the last kRenderWindow
  /// renders plus kRenderMarginNs before it (a camera exposes and reads out on its own, so its
  /// frame's cost should not land on the cores while the daemon processes the frame before);
  /// at once (INT64_MIN) while fewer renders are known (`longest_render_ns` < 0).
  static int64_t render_start_ns(int64_t due_ns, int64_t longest_render_ns);
  /// When the next frame's render starts (CLOCK_MONOTONIC ns; INT64_MIN: at the next call).
  int64_t next_render_ns() const { return render_start_ns(due_ns(frame_), longest_render_ns()); }
  /// Frames rendered so far.
  uint64_t renders() const { return render_count_; }
  static constexpr size_t kRenderWindow = 32;
  static constexpr int64_t kRenderMarginNs = 1'000'000;

 private:
  int64_t due_ns(int64_t frame) const;
  int64_t longest_render_ns() const;  // -1 until kRenderWindow renders are known
  int64_t capture_time_ns(int64_t frame) const;
  void render(int64_t frame, cv::Mat& out);

  Side side_;
  std::shared_ptr<StartClock> clock_;
  std::unique_ptr<PouringScene> pouring_;
  std::unique_ptr<const WalkingScene> walking_;
  StereoCalibration calibration_;
  double fps_ = 60.0;
  double slow_motion_ = 1.0;            // config.slow_motion (pouring scenes)
  std::vector<cv::Mat> walking_cache_;  // rendered walking frames by scene index
  std::string name_;
  int64_t t_first_ns_ = 0;
  int64_t anchor_ns_ = 0;
  int64_t frame_ = 0;
  int64_t rendered_ = -1;  // frame held in rendered_gray_
  cv::Mat rendered_gray_;
  std::array<int64_t, kRenderWindow> render_ns_{};  // the last renders' durations, a ring
  size_t render_count_ = 0;
  std::atomic<SourceState> state_{SourceState::kStarting};
  std::atomic<uint64_t> dropped_{0};
};

}  // namespace stereoflow

namespace stereoflow {
/// The true calibration of the synthetic scene `config` names (without rendering a frame).
StereoCalibration synthetic_calibration(const SourceConfig& config);
}  // namespace stereoflow
