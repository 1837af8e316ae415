#include "daemon/capture/synthetic_source.hpp"

#include "daemon/core/input_error.hpp"

#include <algorithm>
#include <cmath>

namespace stereoflow {

namespace {
WalkingSceneParams walking_params(const SourceConfig& c) {
  return walking_scenario(c.scenario, static_cast<uint32_t>(c.seed), {c.width, c.height}, c.fps);
}
}  // namespace

StereoCalibration synthetic_calibration(const SourceConfig& config) {
  if (is_walking_scenario(config.scenario))
    return WalkingScene(walking_params(config)).calibration();
  // Every pouring scenario is filmed by the same rig: the name is checked, and no scene is built
  // (building one ray-traces both cameras' backgrounds: about a minute under TSan).
  (void)pouring_scenario(config.scenario);
  return pouring_rig_calibration();
}

SyntheticSource::SyntheticSource(const SourceConfig& config, Side side,
                                 std::shared_ptr<StartClock> clock)
    : side_(side), clock_(clock ? std::move(clock) : std::make_shared<StartClock>()) {
  if (!(config.slow_motion >= 1.0 && config.slow_motion <= 100.0))
    throw InputError(
        std::string(side == Side::kLeft ? "cameras.left" : "cameras.right") + ".slow_motion",
        "expected 1..100");
  if (is_walking_scenario(config.scenario) && config.slow_motion != 1.0)
    throw InputError(
        std::string(side == Side::kLeft ? "cameras.left" : "cameras.right") + ".slow_motion",
        "pouring scenarios only (the walking scene has fps)");
  slow_motion_ = config.slow_motion;
  if (is_walking_scenario(config.scenario) && config.right_offset_ms >= 0)
    throw InputError(
        std::string(side == Side::kLeft ? "cameras.left" : "cameras.right") + ".right_offset_ms",
        "pouring scenarios only (the walking scene's cameras are synchronized)");
  if (is_walking_scenario(config.scenario)) {
    walking_ = std::make_unique<const WalkingScene>(walking_params(config));
    calibration_ = walking_->calibration();
    fps_ = walking_->params().fps;
    walking_cache_.resize(static_cast<size_t>(std::max(1.0, std::round(kWalkingCycleS * fps_))) +
                          1);
  } else {
    const int64_t offset_ns =
        config.right_offset_ms < 0 ? -1 : std::llround(config.right_offset_ms * 1e6);
    pouring_ =
        std::make_unique<PouringScene>(pouring_scenario(config.scenario), config.seed, offset_ns);
    calibration_ = pouring_->calibration();
    fps_ = pouring_->fps();
  }
  name_ = "synthetic:" + config.scenario + (side == Side::kLeft ? ":left" : ":right");
  t_first_ns_ = walking_ ? walking_->t_ns(0)
                         : std::min(pouring_->capture_time_ns(Side::kLeft, 0),
                                    pouring_->capture_time_ns(Side::kRight, 0));
}

int64_t SyntheticSource::capture_time_ns(int64_t frame) const {
  // The walking rig's two cameras are synchronized; t_ns takes any index.
  if (walking_) return walking_->t_ns(static_cast<int>(frame % 1'000'000'000));
  return pouring_->capture_time_ns(side_, frame);
}

int SyntheticSource::walking_index(int64_t frame) const {
  const int64_t n = static_cast<int64_t>(walking_cache_.size()) - 1;
  if (n <= 0) return 0;
  const int64_t k = frame % (2 * n);
  return static_cast<int>(k <= n ? k : 2 * n - k);
}

void SyntheticSource::render(int64_t frame, cv::Mat& out) {
  if (!walking_) {
    pouring_->render(side_, frame, out);
    return;
  }
  const int k = walking_index(frame);
  cv::Mat& cached = walking_cache_[static_cast<size_t>(k)];
  if (cached.empty()) {
    // The same noise seeds as WalkingScene::render (right = left + 3).
    const uint32_t seed = walking_->params().seed * 2u + static_cast<uint32_t>(k) * 7u +
                          (side_ == Side::kRight ? 3u : 0u);
    walking_->render_side(walking_->time_s(k), side_, seed, cached);
  }
  cached.copyTo(out);
}

int64_t SyntheticSource::render_start_ns(int64_t due_ns, int64_t longest_render_ns) {
  if (longest_render_ns < 0) return INT64_MIN;  // nothing measured yet: at once
  return due_ns - 2 * longest_render_ns - kRenderMarginNs;
}

int64_t SyntheticSource::longest_render_ns() const {
  if (render_count_ < render_ns_.size()) return -1;
  return *std::max_element(render_ns_.begin(), render_ns_.end());
}

int64_t SyntheticSource::due_ns(int64_t frame) const {
  // Slow motion adds whole frame periods only, so the left/right offset and jitter (what the
  // pairer sees) are those of real time.
  const double extra = (slow_motion_ - 1.0) * 1e9 / fps_ * static_cast<double>(frame);
  return anchor_ns_ + (capture_time_ns(frame) - t_first_ns_) +
         static_cast<int64_t>(std::llround(extra));
}

bool SyntheticSource::next(CapturedFrame& out, std::chrono::milliseconds timeout) {
  const int64_t now = monotonic_now_ns();
  const int64_t deadline = now + timeout.count() * 1'000'000;
  if (state_ == SourceState::kStarting && anchor_ns_ == 0) anchor_ns_ = clock_->anchor_ns();

  // Fell behind: a camera overwrites what nobody dequeued. Keep the newest kMaxLagFrames.
  const int64_t period_ns = static_cast<int64_t>(1e9 * slow_motion_ / fps_);
  const int64_t lag = (now - due_ns(frame_)) / period_ns;
  if (lag > kMaxLagFrames) {
    const int64_t skip = lag - kMaxLagFrames;
    frame_ += skip;
    dropped_ += uint64_t(skip);
  }
  // Rendered shortly before it is due, so that it leaves on time and the render (the simulated
  // camera's own work) does not share the cores with the daemon's work on the frame just
  // delivered.
  const int64_t due = due_ns(frame_);
  if (rendered_ != frame_) {
    const int64_t start = render_start_ns(due, longest_render_ns());
    if (start > deadline) {
      sleep_until_monotonic_ns(deadline);
      return false;
    }
    sleep_until_monotonic_ns(start);
    const int64_t t0 = monotonic_now_ns();
    render(frame_, rendered_gray_);
    render_ns_[render_count_++ % render_ns_.size()] = monotonic_now_ns() - t0;
    rendered_ = frame_;
  }
  if (due > deadline) {
    sleep_until_monotonic_ns(deadline);
    return false;  // keeps the rendered frame for the next call
  }
  sleep_until_monotonic_ns(due);
  std::swap(out.gray, rendered_gray_);
  rendered_ = -1;
  out.t_ns = due;
  out.sequence = uint64_t(frame_);
  ++frame_;
  state_ = SourceState::kStreaming;
  return true;
}

}  // namespace stereoflow
