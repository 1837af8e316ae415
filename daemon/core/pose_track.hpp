// Time-stamped camera poses (the camera rides on the robot's wrist) and their interpolation at
// a frame's capture time.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include <opencv2/core.hpp>

namespace stereoflow {

/// A bounded history of T_world_camera samples, queried at capture times. Between two samples
/// the pose is interpolated (translation linearly, rotation by quaternion slerp); before the
/// first sample the first is used and after the last the last is held (no extrapolation: a
/// stale pose is safer than a guessed one). Fixed capacity, no allocation.
class PoseTrack {
 public:
  static constexpr size_t kCapacity = 256;

  /// A track that returns `initial` until the first sample is added.
  explicit PoseTrack(const cv::Matx44d& initial = cv::Matx44d::eye());

  /// Adds a sample. Samples older than the newest one are inserted in order; the oldest sample
  /// is dropped when full.
  void add(int64_t t_ns, const cv::Matx44d& T_world_camera);
  /// Forgets all samples and returns `initial` from now on.
  void reset(const cv::Matx44d& initial);
  /// The pose at time t_ns.
  cv::Matx44d at(int64_t t_ns) const;
  size_t size() const { return size_; }

 private:
  struct Sample {
    int64_t t_ns;
    cv::Matx44d T;
  };
  const Sample& get(size_t i) const { return ring_[(head_ + i) % kCapacity]; }

  cv::Matx44d initial_;
  std::array<Sample, kCapacity> ring_{};
  size_t head_ = 0;
  size_t size_ = 0;
};

/// Interpolates between two rigid transforms, s in [0, 1].
cv::Matx44d interpolate_pose(const cv::Matx44d& a, const cv::Matx44d& b, double s);

}  // namespace stereoflow
