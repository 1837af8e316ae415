#include "daemon/core/rectification.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace stereoflow {

Rectifier::Rectifier(const StereoCalibration& calib) : Rectifier(calib, Params{}) {}

Rectifier::Rectifier(const StereoCalibration& calib, const Params& params)
    : calib_(calib), params_(params) {
  cv::Mat R1, R2, P1, P2, Q;
  const cv::Mat K1(calib.K1), K2(calib.K2), R(calib.R), T(calib.T);
  if (calib.model == LensModel::kFisheye) {
    cv::fisheye::stereoRectify(K1, calib.D1, K2, calib.D2, calib.image_size, R, T, R1, R2, P1, P2,
                               Q, cv::CALIB_ZERO_DISPARITY, calib.image_size, params.alpha);
  } else {
    cv::stereoRectify(K1, calib.D1, K2, calib.D2, calib.image_size, R, T, R1, R2, P1, P2, Q,
                      cv::CALIB_ZERO_DISPARITY, params.alpha, calib.image_size);
  }
  R1_ = cv::Matx33d(R1);
  R2_ = cv::Matx33d(R2);
  P1_ = cv::Matx34d(P1);
  P2_ = cv::Matx34d(P2);
  Q_ = cv::Matx44d(Q);
  const cv::Mat* Ks[2] = {&K1, &K2};
  const cv::Mat* Ds[2] = {&calib.D1, &calib.D2};
  const cv::Mat* Rs[2] = {&R1, &R2};
  const cv::Mat* Ps[2] = {&P1, &P2};
  for (int i = 0; i < 2; ++i) {
    // Fixed-point maps (CV_16SC2) halve the memory traffic of remap versus float maps.
    if (calib.model == LensModel::kFisheye) {
      cv::fisheye::initUndistortRectifyMap(*Ks[i], *Ds[i], *Rs[i], *Ps[i], calib.image_size,
                                           CV_16SC2, map1_[i], map2_[i]);
    } else {
      cv::initUndistortRectifyMap(*Ks[i], *Ds[i], *Rs[i], *Ps[i], calib.image_size, CV_16SC2,
                                  map1_[i], map2_[i]);
    }
  }
}

void Rectifier::rectify(Side side, const cv::Mat& gray, cv::Mat& out) const {
  const int i = static_cast<int>(side);
  out.create(calib_.image_size, gray.type());
  cv::remap(gray, out, map1_[i], map2_[i], params_.interpolation, cv::BORDER_CONSTANT);
}

cv::Matx44d Rectifier::T_camera_rectified() const {
  cv::Matx44d T = cv::Matx44d::eye();
  const cv::Matx33d Rt = R1_.t();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T(r, c) = Rt(r, c);
  return T;
}

}  // namespace stereoflow
