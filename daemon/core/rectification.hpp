// Stereo rectification: maps computed once from the calibration, frames remapped into
// caller-owned buffers that are reused from frame to frame.
#pragma once

#include <cstdint>
#include <vector>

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
    /// The rectified cameras keep the calibration's focal length (the mean of the two cameras'
    /// fy) and their image centres stay where the raw optical axes point, so the rectified
    /// image has the raw image's resolution at its centre and, for the barrel distortion of
    /// wide lenses, no invalid corners. `alpha` is then unused. Why: stereoRectify's alpha
    /// scaling finds the valid region by undistorting border points, which does not converge
    /// for strong distortion (k1 ≈ −0.26 on a 110° lens gave f 213 → 159 px and black corners,
    /// i.e. a quarter less resolution on 2–5 px wide streams).
    bool keep_focal = true;
    /// With keep_focal false: free scaling of stereoRectify (0 keeps only valid pixels, the
    /// original code's choice; 1 keeps all source pixels; −1 OpenCV's default).
    double alpha = 0.0;
  };

  explicit Rectifier(const StereoCalibration& calib);
  Rectifier(const StereoCalibration& calib, const Params& params);

  /// Remaps an 8-bit gray frame of `side` (the calibration's size) into `out`, bilinear with
  /// 1/32 px weights, zero outside. `out` is (re)allocated only when its size or type differ,
  /// so passing the same Mat every frame allocates nothing after the first. (cv::remap
  /// allocates scratch buffers on every call, hence the own table-driven remap.)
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
  // Per rectified pixel: offset of the top-left source pixel (-1: outside) and its 5-bit
  // fractions fx | fy << 8; kBorder marks pixels whose 2x2 neighbourhood leaves the image.
  static constexpr uint16_t kBorder = 0x8000;
  std::vector<int32_t> offset_[2];
  std::vector<uint16_t> frac_[2];
};

}  // namespace stereoflow
