// Stereo rectification: maps computed once from the calibration, frames remapped into
// caller-owned buffers that are reused from frame to frame.
#pragma once

#include <opencv2/core.hpp>

#include "daemon/core/stereo_calibration.hpp"

namespace stereoflow {

/// Which camera of the pair.
enum class Side { kLeft = 0, kRight = 1 };

/// Rectifies frames of one stereo pair and holds the rectified geometry (P1, P2, Q, R1, R2)
/// that triangulation and ROI projection need. Immutable after construction, so one instance
/// can be shared by the two camera threads.
class Rectifier {
 public:
  struct Params {
    /// Free scaling of stereoRectify: 0 keeps only valid pixels (the original code's choice).
    double alpha = 0.0;
    /// Interpolation of the remap (cv::INTER_LINEAR, as the original).
    int interpolation = 1;
  };

  explicit Rectifier(const StereoCalibration& calib);
  Rectifier(const StereoCalibration& calib, const Params& params);

  /// Remaps a gray frame of `side` into `out`. `out` is (re)allocated only when its size or
  /// type differ, so passing the same Mat every frame allocates nothing after the first.
  void rectify(Side side, const cv::Mat& gray, cv::Mat& out) const;

  const StereoCalibration& calibration() const { return calib_; }
  cv::Size size() const { return calib_.image_size; }
  /// 3x4 projection matrices of the rectified cameras (rectified-left frame -> pixels).
  const cv::Matx34d& P1() const { return P1_; }
  const cv::Matx34d& P2() const { return P2_; }
  /// 4x4 disparity-to-depth matrix: [X Y Z W]^T = Q [u v d 1]^T, d = u_left - u_right.
  const cv::Matx44d& Q() const { return Q_; }
  /// Rotations from each unrectified camera frame to its rectified frame.
  const cv::Matx33d& R1() const { return R1_; }
  const cv::Matx33d& R2() const { return R2_; }
  /// Rectified focal length (px), principal point (px) and baseline (m).
  double focal_px() const { return P1_(0, 0); }
  cv::Point2d principal_point() const { return {P1_(0, 2), P1_(1, 2)}; }
  double baseline_m() const { return -P2_(0, 3) / P2_(0, 0); }
  /// Disparity (px) of a point at depth z_m along the rectified optical axis.
  double disparity_at_depth(double z_m) const { return focal_px() * baseline_m() / z_m; }
  /// Homogeneous transform from the rectified-left frame to the (unrectified) left camera
  /// frame: X_camera = R1^T X_rectified.
  cv::Matx44d T_camera_rectified() const;

 private:
  StereoCalibration calib_;
  Params params_;
  cv::Matx34d P1_, P2_;
  cv::Matx44d Q_;
  cv::Matx33d R1_, R2_;
  cv::Mat map1_[2], map2_[2];
};

}  // namespace stereoflow
