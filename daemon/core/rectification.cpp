#include "daemon/core/rectification.hpp"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>

namespace stereoflow {

namespace {

/// Replaces stereoRectify's scaled projections by ones with the raw focal length whose common
/// principal point is where the two raw optical axes land (their mean), keeping the rotations.
void keep_focal_length(const StereoCalibration& calib, const cv::Mat& R1, const cv::Mat& R2,
                       cv::Mat& P1, cv::Mat& P2, cv::Mat& Q) {
  const double f = 0.5 * (calib.K1(1, 1) + calib.K2(1, 1));
  const cv::Matx33d Rs[2] = {cv::Matx33d(R1), cv::Matx33d(R2)};
  double cx = 0, cy = 0;
  for (const cv::Matx33d& R : Rs) {
    const cv::Vec3d a = R * cv::Vec3d(0, 0, 1);  // raw optical axis in the rectified frame
    cx += 0.5 * ((calib.image_size.width - 1) * 0.5 - f * a[0] / a[2]);
    cy += 0.5 * ((calib.image_size.height - 1) * 0.5 - f * a[1] / a[2]);
  }
  const double tx = P2.at<double>(0, 3) / P2.at<double>(0, 0);  // rectified baseline (signed), m
  P1 = (cv::Mat_<double>(3, 4) << f, 0, cx, 0, 0, f, cy, 0, 0, 0, 1, 0);
  P2 = (cv::Mat_<double>(3, 4) << f, 0, cx, f * tx, 0, f, cy, 0, 0, 0, 1, 0);
  Q = (cv::Mat_<double>(4, 4) << 1, 0, 0, -cx, 0, 1, 0, -cy, 0, 0, 0, f, 0, 0, -1.0 / tx, 0);
}

}  // namespace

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
  if (params.keep_focal) keep_focal_length(calib, R1, R2, P1, P2, Q);
  R1_ = cv::Matx33d(R1);
  R2_ = cv::Matx33d(R2);
  P1_ = cv::Matx34d(P1);
  P2_ = cv::Matx34d(P2);
  Q_ = cv::Matx44d(Q);
  const cv::Mat* Ks[2] = {&K1, &K2};
  const cv::Mat* Ds[2] = {&calib.D1, &calib.D2};
  const cv::Mat* Rs[2] = {&R1, &R2};
  const cv::Mat* Ps[2] = {&P1, &P2};
  const int W = calib.image_size.width, H = calib.image_size.height;
  for (int i = 0; i < 2; ++i) {
    cv::Mat mx, my;
    if (calib.model == LensModel::kFisheye) {
      cv::fisheye::initUndistortRectifyMap(*Ks[i], *Ds[i], *Rs[i], *Ps[i], calib.image_size,
                                           CV_32FC1, mx, my);
    } else {
      cv::initUndistortRectifyMap(*Ks[i], *Ds[i], *Rs[i], *Ps[i], calib.image_size, CV_32FC1, mx,
                                  my);
    }
    offset_[i].assign(static_cast<size_t>(W) * H, -1);
    frac_[i].assign(static_cast<size_t>(W) * H, 0);
    for (int y = 0; y < H; ++y) {
      const float* px = mx.ptr<float>(y);
      const float* py = my.ptr<float>(y);
      for (int x = 0; x < W; ++x) {
        const int fx32 = static_cast<int>(std::lround(px[x] * 32.0f));
        const int fy32 = static_cast<int>(std::lround(py[x] * 32.0f));
        const int x0 = fx32 >> 5, y0 = fy32 >> 5;  // floor for negatives too
        const size_t k = static_cast<size_t>(y) * W + x;
        if (x0 < -1 || y0 < -1 || x0 >= W || y0 >= H) continue;  // fully outside: stays 0
        uint16_t f = static_cast<uint16_t>((fx32 & 31) | ((fy32 & 31) << 8));
        if (x0 < 0 || y0 < 0 || x0 + 1 >= W || y0 + 1 >= H) {
          // Border pixels keep their (x0 + 1, y0 + 1) so that x0 = -1 / y0 = -1 stay encodable.
          f |= kBorder;
          offset_[i][k] = (y0 + 1) * (W + 1) + (x0 + 1);
        } else {
          offset_[i][k] = y0 * W + x0;
        }
        frac_[i][k] = f;
      }
    }
  }
}

void Rectifier::rectify(Side side, const cv::Mat& gray, cv::Mat& out) const {
  const int i = static_cast<int>(side);
  CV_Assert(gray.type() == CV_8UC1 && gray.size() == calib_.image_size && gray.isContinuous());
  out.create(calib_.image_size, CV_8UC1);
  const int W = calib_.image_size.width, H = calib_.image_size.height;
  const uint8_t* src = gray.data;
  const int32_t* off = offset_[i].data();
  const uint16_t* frac = frac_[i].data();
  for (int y = 0; y < H; ++y) {
    uint8_t* dst = out.ptr<uint8_t>(y);
    const size_t row = static_cast<size_t>(y) * W;
    for (int x = 0; x < W; ++x) {
      const int32_t o = off[row + x];
      const uint16_t f = frac[row + x];
      if (o < 0) {
        dst[x] = 0;
        continue;
      }
      const int fx = f & 31, fy = (f >> 8) & 31;
      int a, b, c, d;
      if (!(f & kBorder)) {
        const uint8_t* p = src + o;
        a = p[0];
        b = p[1];
        c = p[W];
        d = p[W + 1];
      } else {
        // The 2x2 neighbourhood leaves the image: missing pixels count as 0 (BORDER_CONSTANT).
        const int x0 = o % (W + 1) - 1, y0 = o / (W + 1) - 1;
        auto at = [&](int xx, int yy) {
          return (xx >= 0 && yy >= 0 && xx < W && yy < H) ? int(src[yy * W + xx]) : 0;
        };
        a = at(x0, y0);
        b = at(x0 + 1, y0);
        c = at(x0, y0 + 1);
        d = at(x0 + 1, y0 + 1);
      }
      const int top = a * (32 - fx) + b * fx;
      const int bot = c * (32 - fx) + d * fx;
      dst[x] = static_cast<uint8_t>((top * (32 - fy) + bot * fy + 512) >> 10);
    }
  }
}

cv::Matx44d Rectifier::T_camera_rectified() const {
  cv::Matx44d T = cv::Matx44d::eye();
  const cv::Matx33d Rt = R1_.t();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T(r, c) = Rt(r, c);
  return T;
}

}  // namespace stereoflow
