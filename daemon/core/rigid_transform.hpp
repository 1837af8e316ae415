// Small helpers for rigid 4x4 transforms (rotation + translation, last row 0 0 0 1).
#pragma once

#include <opencv2/core.hpp>

namespace stereoflow {

/// The rotation block of a rigid transform.
inline cv::Matx33d rotation_of(const cv::Matx44d& T) {
  return {T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1), T(2, 2)};
}

/// Inverse of a rigid transform without a general 4x4 inversion: [R t]^-1 = [R^T, -R^T t].
inline cv::Matx44d rigid_inverse(const cv::Matx44d& T) {
  const cv::Matx33d Rt = rotation_of(T).t();
  const cv::Vec3d ti = -(Rt * cv::Vec3d(T(0, 3), T(1, 3), T(2, 3)));
  return {Rt(0, 0), Rt(0, 1), Rt(0, 2), ti[0], Rt(1, 0), Rt(1, 1), Rt(1, 2), ti[1],
          Rt(2, 0), Rt(2, 1), Rt(2, 2), ti[2], 0,        0,        0,        1};
}

/// T * [p 1] for a rigid (or any affine) transform.
inline cv::Vec3d transform_point(const cv::Matx44d& T, const cv::Vec3d& p) {
  return {T(0, 0) * p[0] + T(0, 1) * p[1] + T(0, 2) * p[2] + T(0, 3),
          T(1, 0) * p[0] + T(1, 1) * p[1] + T(1, 2) * p[2] + T(1, 3),
          T(2, 0) * p[0] + T(2, 1) * p[1] + T(2, 2) * p[2] + T(2, 3)};
}

}  // namespace stereoflow
