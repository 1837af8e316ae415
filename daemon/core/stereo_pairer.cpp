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

StereoPairer::Cadence StereoPairer::cadence() const {
  if (n_intervals_ < kMinIntervals) return {};
  // The second shortest: one outlier (a burst after a stall) does not set it; a camera that
  // switched to a higher rate does after two intervals. The bound is 2.5 times its distance to
  // the median: a margin that scales with the camera's jitter (the shortest credible interval,
  // median - bound, is about 3.7 standard deviations of Gaussian jitter below the mean).
  std::array<int64_t, kIntervalHistory> v = intervals_;
  const auto end = v.begin() + static_cast<std::ptrdiff_t>(n_intervals_);
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(n_intervals_ / 2), end);
  const int64_t median = v[n_intervals_ / 2];
  std::nth_element(v.begin(), v.begin() + 1,
                   v.begin() + static_cast<std::ptrdiff_t>(n_intervals_ / 2));
  const int64_t low = v[1];
  return {median, (median - low) * 5 / 2};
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
  right_cadence_[at] = cadence();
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
  Cadence c;
  for (size_t i = 0; i < nr_; ++i) {
    const size_t k = (rh_ + i) % kCapacity;
    const Entry& r = rights_[k];
    if (r.t_ns < left.t_ns) {
      before = &r;
      c = right_cadence_[k];
    } else {
      after = &r;
      break;
    }
  }
  // Each rule below is applied whether or not a later frame is already here, so the outcome
  // does not depend on arrival times (docs/algorithms.md has the reasoning).
  const Entry* best = nullptr;
  if (before) {
    const int64_t d_before = left.t_ns - before->t_ns;
    if (c.regular()) {
      // The next right frame comes at least I - J after `before`: when `before` is within I/2
      // the next one is at most J nearer.
      if (2 * d_before <= c.interval_ns) best = before;
      // Otherwise the next one is at most J farther, unless frames were lost in between.
      else if (after)
        best = after->t_ns - left.t_ns <= d_before + c.jitter_ns ? after : before;
    } else {
      // Within half the shortest credible interval nothing later can be nearer.
      if (c.interval_ns > 0 && 2 * d_before <= c.interval_ns - c.jitter_ns)
        best = before;
      else if (after)
        best = after->t_ns - left.t_ns < d_before ? after : before;
    }
  } else {
    best = after;
  }
  if (!best && !force) return false;
  if (!best) best = before;  // forced: the frames at hand
  out.left = left;
  out.right = Entry{};
  out.skew_ns = 0;
  // Pairs further apart than max_skew are not stereo pairs; the other neighbour may be within.
  const Entry* other = best == before ? after : before;
  if (best && std::llabs(best->t_ns - left.t_ns) > params_.max_skew_ns && other) best = other;
  if (best && std::llabs(best->t_ns - left.t_ns) <= params_.max_skew_ns) {
    out.right = *best;
    out.skew_ns = best->t_ns - left.t_ns;
  }
  return true;
}

StereoPairer::Followed StereoPairer::decide_as_recorded(const Entry& left, bool force, Pair& out) {
  // Decisions for left frames this stream does not have (not recorded) are passed over.
  while (next_decision_ < decisions_.size() && decisions_[next_decision_].t_left_ns < left.t_ns)
    ++next_decision_;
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
  const Followed f =
      decisions_.empty() ? Followed::kNoDecision : decide_as_recorded(left, force, out);
  if (f == Followed::kWaiting) return false;
  if (f == Followed::kNoDecision && !decide(left, force, out)) return false;
  lh_ = (lh_ + 1) % kCapacity;
  --nl_;
  return true;
}

}  // namespace stereoflow
