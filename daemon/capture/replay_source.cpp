#include "daemon/capture/replay_source.hpp"

#include <algorithm>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

ReplaySource::ReplaySource(const SourceConfig& config, Side side, std::shared_ptr<StartClock> clock,
                           CaptureLog log)
    : config_(config),
      side_(side),
      clock_(clock ? std::move(clock) : std::make_shared<StartClock>()),
      log_(log ? std::move(log) : stderr_capture_log()),
      sequence_(open_sequence(config.sequence_dir)) {
  name_ = "replay:" + config_.sequence_dir.string() + (side == Side::kLeft ? ":left" : ":right");
  const auto& f = sequence_.frames;
  if (f.empty()) {
    state_ = SourceState::kEnded;
    return;
  }
  // Both sides compute the same origin and span from the whole file, so their frames stay
  // on one time line.
  t_first_ns_ = std::min(f.front().t_left_ns, f.front().t_right_ns);
  // A pass lasts the cameras' recorded span plus one mean frame interval, so the first frame
  // of the next pass follows the last one by a normal interval on both sides.
  const int64_t spread = std::max(f.back().t_left_ns - f.front().t_left_ns,
                                  f.back().t_right_ns - f.front().t_right_ns);
  const int64_t period = f.size() > 1 ? spread / int64_t(f.size() - 1) : 1'000'000'000 / 30;
  span_ns_ = spread + std::max<int64_t>(period, 1);
  index_span_ = f.back().index + 1;
}

int64_t ReplaySource::recorded_t_ns(size_t row) const {
  const auto& fr = sequence_.frames[row];
  return (side_ == Side::kLeft ? fr.t_left_ns : fr.t_right_ns) + int64_t(pass_) * span_ns_;
}

bool ReplaySource::load_current() {
  const auto& fr = sequence_.frames[row_];
  try {
    read_gray(sequence_.dir / (side_ == Side::kLeft ? fr.left : fr.right), loaded_gray_,
              sequence_.calib.image_size);
    loaded_ = true;
  } catch (const InputError& e) {
    // One unreadable image should not end a long replay: report it and skip the frame.
    log_(LogLevel::kError, name_ + ": " + e.what() + "; frame skipped");
    ++dropped_;
    loaded_ = false;
  }
  return loaded_;
}

bool ReplaySource::next(CapturedFrame& out, std::chrono::milliseconds timeout) {
  if (state_ == SourceState::kEnded) return false;
  const int64_t deadline = monotonic_now_ns() + timeout.count() * 1'000'000;
  const int64_t anchor = clock_->anchor_ns();
  for (;;) {
    if (row_ >= sequence_.frames.size()) {
      if (!config_.loop) {
        state_ = SourceState::kEnded;
        log_(LogLevel::kInfo, name_ + ": end of sequence");
        return false;
      }
      row_ = 0;
      ++pass_;
    }
    // Decode before waiting, so the frame leaves at its time rather than a decode later.
    if (!loaded_ && !load_current()) {
      ++row_;
      continue;
    }
    const int64_t t_rec = recorded_t_ns(row_);
    int64_t due = 0;
    if (config_.realtime) {
      due = anchor + (t_rec - t_first_ns_);
      if (due > deadline) {
        sleep_until_monotonic_ns(deadline);
        return false;  // the frame stays loaded for the next call
      }
      sleep_until_monotonic_ns(due);
    }
    std::swap(out.gray, loaded_gray_);  // hand over the buffer; the old one is reused
    loaded_ = false;
    out.t_ns = config_.replay_timestamps == ReplayTimestamps::kRecorded
                   ? t_rec
                   : (config_.realtime ? due : monotonic_now_ns());
    out.sequence = uint64_t(sequence_.frames[row_].index + int64_t(pass_) * index_span_);
    ++row_;
    state_ = SourceState::kStreaming;
    return true;
  }
}

}  // namespace stereoflow
