#include "daemon/core/stereo_pairer.hpp"

#include <cstdlib>
#include <utility>

namespace stereoflow {

void StereoPairer::reset() {
  lh_ = nl_ = rh_ = nr_ = 0;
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

void StereoPairer::push_right(Entry e) {
  if (nr_ == kCapacity) {
    rh_ = (rh_ + 1) % kCapacity;
    --nr_;
  }
  rights_[(rh_ + nr_) % kCapacity] = e;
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
  for (size_t i = 0; i < nr_; ++i) {
    const Entry& r = rights_[(rh_ + i) % kCapacity];
    if (r.t_ns < left.t_ns) {
      before = &r;
    } else {
      after = &r;
      break;
    }
  }
  if (!after && !force) return false;
  const Entry* best = before;
  if (after && (!before || (after->t_ns - left.t_ns) < (left.t_ns - before->t_ns))) best = after;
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
