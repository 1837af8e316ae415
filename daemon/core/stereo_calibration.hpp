// Intrinsics and extrinsics of a stereo pair, as stored in SEQ/calib.yaml (docs/formats.md).
#pragma once

#include <opencv2/core.hpp>

namespace stereoflow {

/// Lens model of both cameras.
enum class LensModel { kPinhole, kFisheye };

/// A calibrated stereo pair. Units: pixels for intrinsics, metres for T.
/// X_right = R * X_left + T (OpenCV's stereoCalibrate convention); the left camera's
/// unrectified optical frame is "the camera frame" everywhere in stereoflow.
struct StereoCalibration {
  cv::Size image_size;
  cv::Matx33d K1 = cv::Matx33d::eye();
  cv::Matx33d K2 = cv::Matx33d::eye();
  cv::Mat D1 = cv::Mat::zeros(1, 5, CV_64F);  ///< distortion, 1xN (N = 4 for fisheye)
  cv::Mat D2 = cv::Mat::zeros(1, 5, CV_64F);
  cv::Matx33d R = cv::Matx33d::eye();
  cv::Vec3d T{-0.1, 0.0, 0.0};
  /// X_world = T_world_camera * X_left (homogeneous). Identity when calib.yaml has none.
  cv::Matx44d T_world_camera = cv::Matx44d::eye();
  LensModel model = LensModel::kPinhole;

  /// Baseline length |T| in metres.
  double baseline_m() const { return cv::norm(T); }
};

}  // namespace stereoflow
