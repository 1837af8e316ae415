#include "daemon/service/camera_step.hpp"

namespace stereoflow {

using namespace std::chrono_literals;

// Lock order: this gate, then a queue (pending(), front_time(), the non-waiting pops). A pop
// that may wait is made without the gate's lock, so a capture thread's push never waits on it.
bool CameraStep::take(int side, FrameQueue& q, CapturedFrame& out,
                      std::chrono::milliseconds timeout, int64_t max_skew_ns, int64_t* arrival) {
  std::unique_lock<std::mutex> lock(mu_);
  busy_[side] = false;
  // Behind: the next frame was here before this side came for it (only this side pops its
  // queue, so what is waiting stays until it takes it or the camera overwrites it).
  behind_[side] = q.pending() > 0;
  cv_.notify_all();
  if (!behind_[side]) {
    // Keeping up: take the next frame when it comes, as without the gate.
    if (side == kLeft)
      left_waiting_ = left_in_step_ = false;
    else
      followed_gen_ = pick_gen_;  // whatever the left announced, this frame is newer
    lock.unlock();
    const bool got = q.pop(out, timeout, arrival);
    lock.lock();
    busy_[side] = got;
    if (got && side == kLeft) note_left(out.t_ns);
    if (got && side == kRight) right_newest_ = out.t_ns;
    return got;
  }
  return side == kLeft ? take_left(q, out, timeout, max_skew_ns, arrival, lock)
                       : take_right(q, out, timeout, max_skew_ns, arrival, lock);
}

bool CameraStep::take_left(FrameQueue& q, CapturedFrame& out, std::chrono::milliseconds timeout,
                           int64_t max_skew_ns, int64_t* arrival,
                           std::unique_lock<std::mutex>& lock) {
  // Wait while the right processes a frame it took behind and has not yet reached the time of
  // the frame this side would take: it would come back to a queue that overwrote the partner.
  const auto right_coming = [&] {
    if (!(busy_[kRight] && behind_[kRight])) return false;
    int64_t head = 0;
    return q.front_time(head) && right_newest_ < head - max_skew_ns;
  };
  // Stays set across a timeout (the caller comes straight back, still behind): a right thread
  // that comes meanwhile waits for this frame rather than take one of its own.
  left_waiting_ = true;
  if (!cv_.wait_for(lock, timeout, [&] { return !right_coming(); })) return false;
  left_waiting_ = false;
  const bool got = q.pop(out, 0ms, arrival);  // it had a frame, and only this thread pops
  busy_[kLeft] = left_in_step_ = got;
  if (got) {
    note_left(out.t_ns);
    ++pick_gen_;
  }
  cv_.notify_all();
  return got;
}

bool CameraStep::take_right(FrameQueue& q, CapturedFrame& out, std::chrono::milliseconds timeout,
                            int64_t max_skew_ns, int64_t* arrival,
                            std::unique_lock<std::mutex>& lock) {
  // The left will announce a frame: about to take behind, or processing a frame it took behind.
  const auto left_will_announce = [&] { return left_waiting_ || (busy_[kLeft] && left_in_step_); };
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    const bool fresh = pick_gen_ != followed_gen_;  // an announcement this side has not used
    const bool may_wait = !fresh && left_will_announce();
    std::array<int64_t, kRecentLeft> recent{};
    const size_t n = left_n_;
    for (size_t i = 0; i < n; ++i)
      recent[i] = left_t_[(left_head_ + kRecentLeft - n + i) % kRecentLeft];
    const bool all_known = left_total_ <= kRecentLeft;
    uint64_t skipped = 0;
    const auto r = q.pop_front_if(
        [&](int64_t t) {
          const bool u = unpairable(t, recent.data(), n, all_known, max_skew_ns);
          skipped += u;
          return u;
        },
        // Taken at once unless it is newer than every left frame taken and a left pick is coming.
        [&](int64_t t) { return !may_wait || (n > 0 && t <= recent[n - 1] + max_skew_ns); }, out,
        arrival);
    unpairable_ += skipped;
    if (r == FrameQueue::FrontPop::kTaken) {
      followed_gen_ = pick_gen_;
      busy_[kRight] = true;
      right_newest_ = out.t_ns;
      if (fresh) ++followed_;
      cv_.notify_all();
      return true;
    }
    if (r == FrameQueue::FrontPop::kEmpty) return false;  // all unpairable: not behind any more
    if (!cv_.wait_until(lock, deadline,
                        [&] { return pick_gen_ != followed_gen_ || !left_will_announce(); }))
      return false;
  }
}

void CameraStep::note_left(int64_t t_ns) {
  left_t_[left_head_] = t_ns;
  left_head_ = (left_head_ + 1) % kRecentLeft;
  if (left_n_ < kRecentLeft) ++left_n_;
  ++left_total_;
}

bool CameraStep::unpairable(int64_t t_right_ns, const int64_t* recent_left_ns, size_t n,
                            bool all_known, int64_t max_skew_ns) {
  if (n == 0) return false;
  if (t_right_ns >= recent_left_ns[n - 1] - max_skew_ns)
    return false;  // a later left frame may come
  if (!all_known && t_right_ns < recent_left_ns[0] - max_skew_ns)
    return false;  // a forgotten one may
  for (size_t i = 0; i < n; ++i) {
    const int64_t d = t_right_ns - recent_left_ns[i];
    if (d <= max_skew_ns && d >= -max_skew_ns) return false;
  }
  return true;
}

uint64_t CameraStep::followed() const {
  std::lock_guard<std::mutex> lock(mu_);
  return followed_;
}

uint64_t CameraStep::unpairable_dropped() const {
  std::lock_guard<std::mutex> lock(mu_);
  return unpairable_;
}

}  // namespace stereoflow
