#include "daemon/core/stereo_pairer.hpp"

#include <algorithm>
#include <cstdlib>
#include <utility>

namespace stereoflow {

void StereoPairer::reset() {
  lh_ = nl_ = rh_ = nr_ = 0;
  n_intervals_ = next_interval_ = 0;
  last_right_t_ns_ = INT64_MIN;
  expire_before_ns_ = INT64_MIN;
  finished_ = false;
  dropped_left_ = 0;
  next_decision_ = 0;
}

void StereoPairer::follow(std::vector<Decision> decisions) {
  decisions_ = std::move(decisions);
  next_decision_ = 0;
}

void StereoPairer::push_left(Entry e) {
  if (nl_ == kCapacity) {
    lh_ = (lh_ + 1) % kCapacity;
    --nl_;
    ++dropped_left_;
  }
  lefts_[(lh_ + nl_) % kCapacity] = e;
  ++nl_;
}

int64_t StereoPairer::shortest_credible_interval_ns() const {
  if (n_intervals_ < kMinIntervals) return 0;
  // The second shortest: one outlier (a burst after a stall) does not set it; a camera that
  // switched to a higher rate does after two intervals. Less 1.5 times its distance to the
  // median: a margin that scales with the camera's jitter (about 3.7 standard deviations of
  // Gaussian jitter below the mean in all).
  std::array<int64_t, kIntervalHistory> v = intervals_;
  const auto end = v.begin() + static_cast<std::ptrdiff_t>(n_intervals_);
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(n_intervals_ / 2), end);
  const int64_t median = v[n_intervals_ / 2];
  std::nth_element(v.begin(), v.begin() + 1, v.begin() + static_cast<std::ptrdiff_t>(n_intervals_ / 2));
  const int64_t low = v[1];
  return std::max<int64_t>(0, low - (median - low) * 3 / 2);
}

void StereoPairer::push_right(Entry e) {
  if (last_right_t_ns_ != INT64_MIN && e.t_ns > last_right_t_ns_) {
    intervals_[next_interval_] = e.t_ns - last_right_t_ns_;
    next_interval_ = (next_interval_ + 1) % kIntervalHistory;
    n_intervals_ = std::min(n_intervals_ + 1, kIntervalHistory);
  }
  last_right_t_ns_ = e.t_ns;
  if (nr_ == kCapacity) {
    rh_ = (rh_ + 1) % kCapacity;
    --nr_;
  }
  const size_t at = (rh_ + nr_) % kCapacity;
  rights_[at] = e;
  right_credible_ns_[at] = shortest_credible_interval_ns();
  ++nr_;
}

void StereoPairer::expire(int64_t now_ns, int64_t wait_ns) { expire_before_ns_ = now_ns - wait_ns; }

bool StereoPairer::decide(const Entry& left, bool force, Pair& out) {
  // Drop right frames that a later left frame can no longer prefer: while the second-oldest
  // right is still at or before this left frame, the oldest is never nearer than it.
  while (nr_ >= 2 && rights_[(rh_ + 1) % kCapacity].t_ns <= left.t_ns) {
    rh_ = (rh_ + 1) % kCapacity;
    --nr_;
  }
  const Entry* before = nullptr;
  const Entry* after = nullptr;
  int64_t before_credible_ns = 0;
  for (size_t i = 0; i < nr_; ++i) {
    const size_t k = (rh_ + i) % kCapacity;
    const Entry& r = rights_[k];
    if (r.t_ns < left.t_ns) {
      before = &r;
      before_credible_ns = right_credible_ns_[k];
    } else {
      after = &r;
      break;
    }
  }
  // The next right frame comes at least the shortest credible interval after `before`: when
  // `before` is within half of it, nothing later can be nearer. Taken whether or not a later
  // frame is already here, so the outcome does not depend on arrival times.
  const bool before_certain = before && 2 * (left.t_ns - before->t_ns) <= before_credible_ns;
  if (!after && !force && !before_certain) return false;
  const Entry* best = before;
  if (!before_certain && after && (!before || (after->t_ns - left.t_ns) < (left.t_ns - before->t_ns))) best = after;
  out.left = left;
  out.right = Entry{};
  out.skew_ns = 0;
  if (best && std::llabs(best->t_ns - left.t_ns) <= params_.max_skew_ns) {
    out.right = *best;
    out.skew_ns = best->t_ns - left.t_ns;
  }
  return true;
}

StereoPairer::Followed StereoPairer::decide_as_recorded(const Entry& left, bool force, Pair& out) {
  // Decisions for left frames this stream does not have (not recorded) are passed over.
  while (next_decision_ < decisions_.size() && decisions_[next_decision_].t_left_ns < left.t_ns) ++next_decision_;
  if (next_decision_ == decisions_.size() || decisions_[next_decision_].t_left_ns != left.t_ns)
    return Followed::kNoDecision;
  const int64_t t_right = decisions_[next_decision_].t_right_ns;
  out.left = left;
  out.right = Entry{};
  out.skew_ns = 0;
  if (t_right != kUnpaired) {
    size_t i = 0;
    while (i < nr_ && rights_[(rh_ + i) % kCapacity].t_ns < t_right) ++i;
    if (i == nr_) return force ? Followed::kNoDecision : Followed::kWaiting;
    const Entry r = rights_[(rh_ + i) % kCapacity];
    if (r.t_ns != t_right) return Followed::kNoDecision;  // that right frame is not in this stream
    // Recorded decisions go forward in time: no later left frame wants the older right ones.
    rh_ = (rh_ + i) % kCapacity;
    nr_ -= i;
    out.right = r;
    out.skew_ns = r.t_ns - left.t_ns;
  }
  ++next_decision_;
  return Followed::kDecided;
}

bool StereoPairer::pop(Pair& out) {
  if (nl_ == 0) return false;
  const Entry left = lefts_[lh_];
  const bool force = finished_ || left.t_ns < expire_before_ns_;
  const Followed f = decisions_.empty() ? Followed::kNoDecision : decide_as_recorded(left, force, out);
  if (f == Followed::kWaiting) return false;
  if (f == Followed::kNoDecision && !decide(left, force, out)) return false;
  lh_ = (lh_ + 1) % kCapacity;
  --nl_;
  return true;
}

}  // namespace stereoflow
