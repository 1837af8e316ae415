#include "daemon/core/rectification.hpp"

#include <random>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace stereoflow {
namespace {

StereoCalibration rig() {
  StereoCalibration c;
  c.image_size = {320, 240};
  c.K1 = {200, 0, 161, 0, 201, 119, 0, 0, 1};
  c.K2 = {202, 0, 158, 0, 202, 122, 0, 0, 1};
  c.D1 = (cv::Mat_<double>(1, 5) << -0.25, 0.07, 0.001, -0.001, 0.0);
  c.D2 = (cv::Mat_<double>(1, 5) << -0.24, 0.06, -0.0005, 0.0008, 0.0);
  cv::Mat R;
  cv::Rodrigues(cv::Vec3d(0.01, -0.015, 0.005), R);
  c.R = cv::Matx33d(R);
  c.T = {-0.096, 0.001, 0.0005};
  return c;
}

TEST(Rectifier, MatchesOpenCvRemapWithinOneGrayLevel) {
  const StereoCalibration c = rig();
  Rectifier r(c);
  cv::Mat img(c.image_size, CV_8UC1);
  cv::randu(img, 0, 256);
  cv::GaussianBlur(img, img, {0, 0}, 1.5);
  for (Side side : {Side::kLeft, Side::kRight}) {
    const int i = static_cast<int>(side);
    cv::Mat m1, m2, ref, ours;
    cv::initUndistortRectifyMap(i == 0 ? cv::Mat(c.K1) : cv::Mat(c.K2), i == 0 ? c.D1 : c.D2,
                                i == 0 ? cv::Mat(r.R1()) : cv::Mat(r.R2()),
                                i == 0 ? cv::Mat(r.P1()) : cv::Mat(r.P2()), c.image_size, CV_16SC2,
                                m1, m2);
    cv::remap(img, ref, m1, m2, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    r.rectify(side, img, ours);
    cv::Mat diff;
    cv::absdiff(ref, ours, diff);
    double maxv = 0;
    cv::minMaxLoc(diff, nullptr, &maxv);
    EXPECT_LE(maxv, 1.0) << "side " << i;
  }
}

TEST(Rectifier, RectifiedRowsAreEpipolar) {
  // A 3D point projected through the raw cameras lands on the same rectified row in both.
  const StereoCalibration c = rig();
  Rectifier r(c);
  std::vector<cv::Point3d> X = {{0.02, -0.03, 0.5}, {-0.1, 0.05, 0.8}, {0.15, 0.1, 0.4}};
  std::vector<cv::Point2d> pl, pr, ul, ur;
  cv::projectPoints(X, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), cv::Mat(c.K1), c.D1, pl);
  cv::Mat rv;
  cv::Rodrigues(cv::Mat(c.R), rv);
  cv::projectPoints(X, rv, cv::Mat(c.T), cv::Mat(c.K2), c.D2, pr);
  cv::undistortPoints(pl, ul, cv::Mat(c.K1), c.D1, cv::Mat(r.R1()), cv::Mat(r.P1()));
  cv::undistortPoints(pr, ur, cv::Mat(c.K2), c.D2, cv::Mat(r.R2()), cv::Mat(r.P2()));
  for (size_t k = 0; k < X.size(); ++k) {
    EXPECT_NEAR(ul[k].y, ur[k].y, 1e-3);  // undistortPoints iterates: ~1e-5 px
    const double d = ul[k].x - ur[k].x;
    EXPECT_GT(d, 0) << "disparity is u_left - u_right > 0";
    // Depth along the rectified axis from the disparity.
    const cv::Vec3d Xr = r.R1() * cv::Vec3d(X[k].x, X[k].y, X[k].z);
    EXPECT_NEAR(r.focal_px() * r.baseline_m() / d, Xr[2], 1e-4);
  }
}

TEST(Rectifier, ReusesTheOutputBuffer) {
  const StereoCalibration c = rig();
  Rectifier r(c);
  cv::Mat img(c.image_size, CV_8UC1, cv::Scalar(80)), out;
  r.rectify(Side::kLeft, img, out);
  const uint8_t* data = out.data;
  r.rectify(Side::kRight, img, out);
  EXPECT_EQ(out.data, data);
}

}  // namespace
}  // namespace stereoflow
