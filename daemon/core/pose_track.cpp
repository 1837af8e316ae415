#include "daemon/core/pose_track.hpp"

#include <Eigen/Geometry>

namespace stereoflow {
namespace {

Eigen::Matrix3d rotation_of(const cv::Matx44d& T) {
  Eigen::Matrix3d R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = T(r, c);
  return R;
}

}  // namespace

cv::Matx44d interpolate_pose(const cv::Matx44d& a, const cv::Matx44d& b, double s) {
  const Eigen::Quaterniond qa(rotation_of(a)), qb(rotation_of(b));
  const Eigen::Matrix3d R = qa.slerp(s, qb).normalized().toRotationMatrix();
  cv::Matx44d out = cv::Matx44d::eye();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out(r, c) = R(r, c);
    out(r, 3) = (1 - s) * a(r, 3) + s * b(r, 3);
  }
  return out;
}

PoseTrack::PoseTrack(const cv::Matx44d& initial) : initial_(initial) {}

void PoseTrack::reset(const cv::Matx44d& initial) {
  initial_ = initial;
  head_ = 0;
  size_ = 0;
}

void PoseTrack::add(int64_t t_ns, const cv::Matx44d& T) {
  if (size_ == kCapacity) {
    head_ = (head_ + 1) % kCapacity;
    --size_;
  }
  // Insertion from the back keeps the ring sorted; out-of-order samples are rare and recent.
  size_t pos = size_;
  while (pos > 0 && get(pos - 1).t_ns > t_ns) {
    ring_[(head_ + pos) % kCapacity] = get(pos - 1);
    --pos;
  }
  if (pos > 0 && get(pos - 1).t_ns == t_ns) {
    // Same time stamp: the newer sample replaces the older; close the gap opened above.
    for (size_t i = pos; i < size_; ++i) ring_[(head_ + i) % kCapacity] = get(i + 1);
    ring_[(head_ + pos - 1) % kCapacity] = {t_ns, T};
    return;
  }
  ring_[(head_ + pos) % kCapacity] = {t_ns, T};
  ++size_;
}

cv::Matx44d PoseTrack::at(int64_t t_ns) const {
  if (size_ == 0) return initial_;
  if (t_ns <= get(0).t_ns) return get(0).T;
  if (t_ns >= get(size_ - 1).t_ns) return get(size_ - 1).T;
  size_t lo = 0, hi = size_ - 1;  // invariant: t(lo) < t_ns < t(hi)
  while (hi - lo > 1) {
    const size_t mid = (lo + hi) / 2;
    if (get(mid).t_ns <= t_ns)
      lo = mid;
    else
      hi = mid;
  }
  const Sample& a = get(lo);
  const Sample& b = get(hi);
  const double s = static_cast<double>(t_ns - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
  return interpolate_pose(a.T, b.T, s);
}

}  // namespace stereoflow
