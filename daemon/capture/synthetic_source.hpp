// The synthetic pouring scene as a live camera: frames rendered at the scene's 60 FPS,
// paced against CLOCK_MONOTONIC. The daemon's default source, so a fresh install shows
// something real without cameras.
#pragma once

#include <atomic>
#include <memory>
#include <string>

#include "daemon/capture/frame_source.hpp"
#include "daemon/capture/source_config.hpp"
#include "daemon/capture/start_clock.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {

/// One camera of the pouring scene. Each side owns its own PouringScene built from the same
/// scenario and seed (rendering is deterministic, so the two instances agree and need no
/// locking). Frame i is due at anchor + (scene.capture_time_ns(side, i) - first capture
/// time), which carries the scene's per-camera offset and jitter; its timestamp is that due
/// time. Frames continue past the scenario's end (the scene loops its script) with the index
/// increasing. A consumer that falls behind by more than `kMaxLagFrames` loses the oldest
/// frames, counted in dropped(), as a camera with a few buffers would.
class SyntheticSource final : public FrameSource {
 public:
  static constexpr int kMaxLagFrames = 4;

  /// Builds the scene (about 0.2 s). Throws InputError for an unknown scenario.
  SyntheticSource(const SourceConfig& config, Side side, std::shared_ptr<StartClock> clock);

  bool next(CapturedFrame& out, std::chrono::milliseconds timeout) override;
  SourceState state() const override { return state_.load(); }
  std::string name() const override { return name_; }
  uint64_t dropped() const override { return dropped_.load(); }

  /// The scene's true calibration (what a calibrated rig would load).
  const StereoCalibration& calibration() const { return scene_.calibration(); }
  const PouringScene& scene() const { return scene_; }

 private:
  int64_t due_ns(int64_t frame) const;

  Side side_;
  std::shared_ptr<StartClock> clock_;
  PouringScene scene_;
  std::string name_;
  int64_t t_first_ns_ = 0;
  int64_t anchor_ns_ = 0;
  int64_t frame_ = 0;
  int64_t rendered_ = -1;  // frame held in rendered_gray_
  cv::Mat rendered_gray_;
  std::atomic<SourceState> state_{SourceState::kStarting};
  std::atomic<uint64_t> dropped_{0};
};

}  // namespace stereoflow
