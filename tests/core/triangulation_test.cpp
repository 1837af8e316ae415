// Triangulation: the exact inverse of the rectified projection, and the whole chain
// project (with distortion) -> rectify -> flow stereo -> triangulate on a realistic rig.
#include "daemon/core/triangulation.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/flow_stereo.hpp"

namespace stereoflow {
namespace {

// A rig like the paper's: wide lenses with barrel distortion, B = 9.6 cm, the right camera
// slightly rotated and offset against the left one.
StereoCalibration realistic_rig(double f_px) {
  StereoCalibration c;
  c.image_size = {640, 480};
  c.K1 = cv::Matx33d(f_px, 0, 322.4, 0, f_px * 1.002, 236.8, 0, 0, 1);
  c.K2 = cv::Matx33d(f_px * 0.995, 0, 316.1, 0, f_px * 0.997, 243.5, 0, 0, 1);
  c.D1 = (cv::Mat_<double>(1, 5) << -0.12, 0.03, 0.0008, -0.0005, 0.0);
  c.D2 = (cv::Mat_<double>(1, 5) << -0.10, 0.02, -0.0006, 0.0004, 0.0);
  cv::Mat R;
  cv::Rodrigues(cv::Vec3d(0.006, -0.012, 0.004), R);
  c.R = cv::Matx33d(R);
  c.T = cv::Vec3d(-0.096, 0.0012, -0.0008);
  return c;
}

// A world pose of the left camera: looking down and forward from 0.5 m above the table.
cv::Matx44d camera_pose() {
  cv::Mat R;
  cv::Rodrigues(cv::Vec3d(-2.2, 0.1, 0.05), R);
  cv::Matx44d T = cv::Matx44d::eye();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T(r, c) = R.at<double>(r, c);
  T(0, 3) = 0.05;
  T(1, 3) = -0.35;
  T(2, 3) = 0.5;
  return T;
}

cv::Vec3d apply(const cv::Matx44d& T, const cv::Vec3d& X) {
  const cv::Vec4d h = T * cv::Vec4d(X[0], X[1], X[2], 1);
  return {h[0], h[1], h[2]};
}

// Every (u, v, d) that P1 / P2 produce from a point in front comes back as that point.
TEST(Triangulator, InvertsTheRectifiedProjection) {
  const Rectifier rect(realistic_rig(400));
  const Triangulator tri(rect);
  const cv::Matx44d T = camera_pose();
  const cv::Matx33d R1 = rect.R1();
  StereoMatches m;
  std::vector<cv::Vec3d> truth;
  for (double z : {0.2, 0.45, 1.2})
    for (double x : {-0.1, 0.0, 0.07})
      for (double y : {-0.05, 0.03}) {
        const cv::Vec3d X_cam(x * z, y * z, z);
        const cv::Vec3d X_rect = R1 * X_cam;
        const cv::Vec3d pl = rect.P1() * cv::Vec4d(X_rect[0], X_rect[1], X_rect[2], 1);
        const cv::Vec3d pr = rect.P2() * cv::Vec4d(X_rect[0], X_rect[1], X_rect[2], 1);
        const double ul = pl[0] / pl[2], vl = pl[1] / pl[2], ur = pr[0] / pr[2];
        ASSERT_NEAR(pr[1] / pr[2], vl, 1e-9);  // rectified: same row
        m.push_back({static_cast<float>(ul), static_cast<float>(vl), static_cast<float>(ul - ur)});
        truth.push_back(apply(T, X_cam));
      }
  std::vector<cv::Point3f> out;
  tri.process(m, T, out);
  ASSERT_EQ(out.size(), truth.size());
  for (size_t i = 0; i < out.size(); ++i) {
    // float (u, v, d) limit the round trip to a few micrometres at 1.2 m.
    EXPECT_NEAR(out[i].x, truth[i][0], 2e-5);
    EXPECT_NEAR(out[i].y, truth[i][1], 2e-5);
    EXPECT_NEAR(out[i].z, truth[i][2], 2e-5);
    EXPECT_GT(m[i].disparity, 0.f);  // d = u_left - u_right > 0 in front
  }
}

// d = 0 is a point at infinity (W = 0) and d < 0 would be behind the cameras: both dropped.
TEST(Triangulator, RejectsInfiniteAndBehindPoints) {
  const Rectifier rect(realistic_rig(400));
  const Triangulator tri(rect);
  const StereoMatches m = {{320, 240, 0.f}, {320, 240, -5.f}, {320, 240, 40.f}, {100, 50, 1e-12f}};
  std::vector<cv::Point3f> out;
  tri.process(m, cv::Matx44d::eye(), out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_NEAR(out[0].z, rect.focal_px() * rect.baseline_m() / 40.0, 0.01);
  cv::Vec3d X;
  EXPECT_FALSE(tri.to_camera(m[0], X));
  EXPECT_FALSE(tri.to_camera(m[1], X));
  EXPECT_TRUE(tri.to_camera(m[2], X));
}

// Renders a vertical tube through P0 into both raw (distorted, unrectified) images with
// cv::projectPoints, rectifies them, matches and triangulates. The points of the row through P0
// average to P0 within tol_m, and every block's centre lies within tol_m of the tube's axis.
void chain_test(double f_px, double radius_m, double tol_m) {
  const StereoCalibration calib = realistic_rig(f_px);
  const Rectifier rect(calib);
  const cv::Matx44d T_wc = camera_pose();
  // Pick P0 so that it projects exactly onto the sample row 244 of the rectified left image.
  const double z_rect = 0.42, u0 = 331.7;
  const int v0 = 244;
  const cv::Vec3d P_rect((u0 - rect.P1()(0, 2)) * z_rect / rect.P1()(0, 0),
                         (v0 - rect.P1()(1, 2)) * z_rect / rect.P1()(1, 1), z_rect);
  const cv::Vec3d P0 = rect.R1().t() * P_rect;  // left camera frame
  // The tube's axis: vertical in the rectified frame (so each row cuts it symmetrically).
  const cv::Vec3d axis = rect.R1().t() * cv::Vec3d(0, 1, 0);

  // Each raw pixel's value is the share of its 4x4 sub-pixel rays (undistorted through the
  // camera's own lens model) that pass within radius_m of the tube's axis: exact geometry, so
  // any error left is the pipeline's.
  cv::Mat raw[2] = {cv::Mat::zeros(calib.image_size, CV_8UC1),
                    cv::Mat::zeros(calib.image_size, CV_8UC1)};
  const double half_len = 0.08;
  const cv::Matx33d Rs[2] = {cv::Matx33d::eye(), calib.R};
  const cv::Vec3d Ts[2] = {cv::Vec3d(0, 0, 0), calib.T};
  const cv::Matx33d Ks[2] = {calib.K1, calib.K2};
  const cv::Mat Ds[2] = {calib.D1, calib.D2};
  for (int cam = 0; cam < 2; ++cam) {
    const cv::Vec3d p0 = Rs[cam] * P0 + Ts[cam];
    const cv::Vec3d a = Rs[cam] * axis;
    cv::Mat rvec;
    cv::Rodrigues(cv::Mat(Rs[cam]), rvec);
    std::vector<cv::Point3d> ends = {cv::Point3d(P0 - axis * half_len),
                                     cv::Point3d(P0 + axis * half_len)};
    std::vector<cv::Point2d> ends_px;
    cv::projectPoints(ends, rvec, cv::Mat(Ts[cam]), Ks[cam], Ds[cam], ends_px);
    const cv::Rect box = cv::Rect(cv::Point(cvFloor(std::min(ends_px[0].x, ends_px[1].x)) - 12,
                                            cvFloor(std::min(ends_px[0].y, ends_px[1].y))),
                                  cv::Point(cvCeil(std::max(ends_px[0].x, ends_px[1].x)) + 12,
                                            cvCeil(std::max(ends_px[0].y, ends_px[1].y)))) &
                         cv::Rect(cv::Point(0, 0), calib.image_size);
    constexpr int kSub = 4;
    std::vector<cv::Point2d> samples, rays;
    for (int v = box.y; v < box.y + box.height; ++v)
      for (int u = box.x; u < box.x + box.width; ++u)
        for (int j = 0; j < kSub; ++j)
          for (int i = 0; i < kSub; ++i)
            samples.emplace_back(u - 0.5 + (i + 0.5) / kSub, v - 0.5 + (j + 0.5) / kSub);
    cv::undistortPoints(samples, rays, Ks[cam], Ds[cam]);
    size_t k = 0;
    for (int v = box.y; v < box.y + box.height; ++v)
      for (int u = box.x; u < box.x + box.width; ++u) {
        int inside = 0;
        for (int s = 0; s < kSub * kSub; ++s, ++k) {
          const cv::Vec3d r(rays[k].x, rays[k].y, 1.0);
          const cv::Vec3d n = r.cross(a);
          if (std::abs(p0.dot(n)) / cv::norm(n) < radius_m) ++inside;
        }
        raw[cam].at<uint8_t>(v, u) = cv::saturate_cast<uint8_t>(255.0 * inside / (kSub * kSub));
      }
  }
  FlowImage L, R;
  rect.rectify(Side::kLeft, raw[0], L.flow);
  rect.rectify(Side::kRight, raw[1], R.flow);

  FlowStereo fs(rect, FlowStereo::Params{});
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_GT(fs.matched_blocks(), 5);
  std::vector<cv::Point3f> world;
  Triangulator tri(rect);
  tri.process(m, T_wc, world);
  ASSERT_EQ(world.size(), m.size());

  const cv::Vec3d P0_world = apply(T_wc, P0);
  const cv::Vec3d axis_world = apply(T_wc, P0 + axis) - P0_world;
  int rows_checked = 0;
  bool saw_p0_row = false;
  for (int v = 4; v < 480; v += 10) {
    cv::Vec3d sum(0, 0, 0);
    int n = 0;
    for (size_t i = 0; i < m.size(); ++i)
      if (m[i].v == v) {
        sum += cv::Vec3d(world[i].x, world[i].y, world[i].z);
        ++n;
      }
    if (n == 0) continue;
    const cv::Vec3d c = sum * (1.0 / n);
    const cv::Vec3d d = c - P0_world;
    const double dist_to_axis = cv::norm(d - axis_world * d.dot(axis_world));
    EXPECT_LT(dist_to_axis, tol_m) << "row " << v << " f " << f_px;
    ++rows_checked;
    if (v == v0) {
      saw_p0_row = true;
      const cv::Vec3d e = rect.R1() * (apply(T_wc.inv(), c) - P0);
      std::printf(
          "f %.0f px: P0 error in the rectified frame (%.2f, %.2f, %.2f) mm, d* %.3f, true d "
          "%.3f\n",
          f_px, e[0] * 1e3, e[1] * 1e3, e[2] * 1e3, fs.block_disparity()[v / 10],
          rect.focal_px() * rect.baseline_m() / z_rect);
      EXPECT_LT(cv::norm(c - P0_world), tol_m)
          << "P0 error " << cv::norm(c - P0_world) << " f " << f_px;
    }
  }
  EXPECT_TRUE(saw_p0_row);
  EXPECT_GT(rows_checked, 5);
}

TEST(Triangulator, KnownPointSurvivesProjectRectifyMatchTriangulate) {
  chain_test(400, 0.004, 1e-3);
}
// At the paper's f = 185 px (about 220 px after rectification) one pixel of disparity is 10 mm
// of depth at 0.42 m and the tube is only 4 px wide: the sub-pixel fit reaches ~0.15 px there,
// so the bound is 2 mm (measured ~1.2 mm).
TEST(Triangulator, KnownPointSurvivesTheChainAtThePapersFocalLength) {
  chain_test(185, 0.004, 2e-3);
}

}  // namespace
}  // namespace stereoflow
