#include "daemon/capture/synthetic_source.hpp"

#include <algorithm>

namespace stereoflow {

SyntheticSource::SyntheticSource(const SourceConfig& config, Side side, std::shared_ptr<StartClock> clock)
    : side_(side),
      clock_(clock ? std::move(clock) : std::make_shared<StartClock>()),
      scene_(pouring_scenario(config.scenario), config.seed) {
  name_ = "synthetic:" + config.scenario + (side == Side::kLeft ? ":left" : ":right");
  t_first_ns_ = std::min(scene_.capture_time_ns(Side::kLeft, 0), scene_.capture_time_ns(Side::kRight, 0));
}

int64_t SyntheticSource::due_ns(int64_t frame) const {
  return anchor_ns_ + (scene_.capture_time_ns(side_, frame) - t_first_ns_);
}

bool SyntheticSource::next(CapturedFrame& out, std::chrono::milliseconds timeout) {
  const int64_t now = monotonic_now_ns();
  const int64_t deadline = now + timeout.count() * 1'000'000;
  if (state_ == SourceState::kStarting && anchor_ns_ == 0) anchor_ns_ = clock_->anchor_ns();

  // Fell behind: a camera overwrites what nobody dequeued. Keep the newest kMaxLagFrames.
  const int64_t period_ns = static_cast<int64_t>(1e9 / scene_.fps());
  const int64_t lag = (now - due_ns(frame_)) / period_ns;
  if (lag > kMaxLagFrames) {
    const int64_t skip = lag - kMaxLagFrames;
    frame_ += skip;
    dropped_ += uint64_t(skip);
  }
  // Render ahead of the due time so the frame leaves on time.
  if (rendered_ != frame_) {
    scene_.render(side_, frame_, rendered_gray_);
    rendered_ = frame_;
  }
  const int64_t due = due_ns(frame_);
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
