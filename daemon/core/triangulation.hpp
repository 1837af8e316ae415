// Triangulation of flow-stereo matches into 3D points in the world frame.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/core/stereo_match.hpp"

namespace stereoflow {

/// Turns rectified matches (u, v, d) into world points: [X Y Z W] = Q [u v d 1], divided by W,
/// rotated from the rectified-left frame into the left camera's unrectified optical frame
/// (R1^T) and mapped to the world with T_world_camera (X_world = T_world_camera * X_left).
/// Matches whose W is ~0 (d ~ 0, a point at infinity) or whose depth is not positive are
/// dropped, so the output can be shorter than the input.
class Triangulator {
 public:
  explicit Triangulator(const Rectifier& rect);

  /// `world_out` is cleared and filled in match order (minus the dropped ones); it never shrinks
  /// its capacity, so a steady stream of frames allocates nothing after warm-up.
  void process(const StereoMatches& m, const cv::Matx44d& T_world_camera,
               std::vector<cv::Point3f>& world_out) const;

  /// One match in the left camera's unrectified optical frame; false when it is rejected.
  bool to_camera(const StereoMatch& m, cv::Vec3d& X_camera) const;

 private:
  cv::Matx44d Q_;
  cv::Matx33d R1t_;
};

}  // namespace stereoflow
