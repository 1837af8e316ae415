// A distorted, slightly rotated stereo rig for the image-plane tests (ROI masks, the source
// container's silhouette), and a pose that makes the world its rectified-left frame.
#pragma once

#include <opencv2/calib3d.hpp>

#include "daemon/core/rectification.hpp"

namespace stereoflow::test {

inline StereoCalibration rectified_test_rig() {
  StereoCalibration c;
  c.image_size = {640, 480};
  c.K1 = cv::Matx33d(400, 0, 322, 0, 400, 237, 0, 0, 1);
  c.K2 = cv::Matx33d(398, 0, 317, 0, 399, 242, 0, 0, 1);
  c.D1 = (cv::Mat_<double>(1, 5) << -0.1, 0.02, 0, 0, 0);
  c.D2 = (cv::Mat_<double>(1, 5) << -0.09, 0.02, 0, 0, 0);
  cv::Mat R;
  cv::Rodrigues(cv::Vec3d(0.004, -0.01, 0.003), R);
  c.R = cv::Matx33d(R);
  c.T = cv::Vec3d(-0.096, 0.001, 0);
  return c;
}

// A pose that makes the world frame the rectified-left frame (X_world = R1 X_left), so that
// volumes can be placed directly in front of the rectified cameras.
inline cv::Matx44d world_is_rectified(const Rectifier& rect) {
  cv::Matx44d T = cv::Matx44d::eye();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T(r, c) = rect.R1()(r, c);
  return T;
}

// The pixel of a rectified-left point X through a rectified projection P.
inline cv::Point2d project(const cv::Matx34d& P, const cv::Vec3d& X) {
  const cv::Vec3d h = P * cv::Vec4d(X[0], X[1], X[2], 1);
  return {h[0] / h[2], h[1] / h[2]};
}

}  // namespace stereoflow::test
