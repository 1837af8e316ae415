#include "daemon/core/ego_motion.hpp"

#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

const DisparityGeometry kGeom = DisparityGeometry::pinhole(480.0, 160.0, 120.0, 0.12);

// A depth-flow field of a static scene seen by a moving rig, with a block of "walkers".
DepthFlowField make_field(const RigidMotion& m, double noise_m, bool walkers) {
  const cv::Size size(320, 240);
  DepthFlowField f;
  f.position_m.create(size, CV_32FC3);
  f.prev_position_m.create(size, CV_32FC3);
  f.velocity_mps.create(size, CV_32FC3);
  f.motion_px.create(size, CV_32FC3);
  f.valid.create(size, CV_8UC1);
  f.dt_s = 1.0 / 30.0;
  cv::RNG rng(7);
  for (int v = 0; v < size.height; ++v)
    for (int u = 0; u < size.width; ++u) {
      const double z = 2.0 + 6.0 * (0.5 + 0.5 * std::sin(u * 0.05) * std::cos(v * 0.07));
      const cv::Vec3d p0((u - 160.0) / 480.0 * z, (v - 120.0) / 480.0 * z, z);
      cv::Vec3d p1 = m.apply(p0);
      if (walkers && u > 100 && u < 180 && v > 60 && v < 200) p1 += cv::Vec3d(0.05, 0, 0.02);
      const cv::Vec3d n(rng.gaussian(noise_m), rng.gaussian(noise_m), rng.gaussian(noise_m * z));
      f.prev_position_m.at<cv::Vec3f>(v, u) = cv::Vec3f(p0);
      f.position_m.at<cv::Vec3f>(v, u) = cv::Vec3f(p1 + n);
      f.valid.at<uint8_t>(v, u) = 255;
    }
  return f;
}

RigidMotion motion(double yaw, cv::Vec3d t) {
  RigidMotion m;
  cv::Rodrigues(cv::Vec3d(0, yaw, 0), m.R);
  m.t = t;
  return m;
}

TEST(EgoMotion, EstimatesRigidMotionDespiteMovingObjects) {
  const RigidMotion truth = motion(0.004, {0.002, 0.0, -0.017});
  const DepthFlowField field = make_field(truth, 0.001, true);
  EgoMotion::Params p;
  p.source = EgoMotion::Source::kEstimated;
  EgoMotion ego(kGeom, p);
  RelativeFlow rel;
  ego.process(field, nullptr, 0, 33'333'333, rel);
  ASSERT_TRUE(rel.has_motion);
  EXPECT_TRUE(rel.estimated);
  EXPECT_LT(cv::norm(rel.motion.t - truth.t), 0.0015);
  EXPECT_LT(cv::norm(cv::Mat(rel.motion.R - truth.R)), 5e-4);
  // Static pixels have (almost) no relative motion, walkers keep theirs.
  const cv::Vec3f still = rel.velocity_mps.at<cv::Vec3f>(30, 30);
  const cv::Vec3f walker = rel.velocity_mps.at<cv::Vec3f>(130, 140);
  EXPECT_LT(std::abs(still[0]), 0.15f);
  EXPECT_NEAR(walker[0], 0.05f * 30.f, 0.2f);

  // Deterministic: a second run gives the same motion.
  RelativeFlow again;
  ego.process(field, nullptr, 0, 33'333'333, again);
  EXPECT_EQ(again.motion.t, rel.motion.t);
}

TEST(EgoMotion, UsesOdometryWhenItCoversTheFrames) {
  // Base drives 0.1 m forward (+x); the camera looks along base x: static points come 0.1 m
  // closer along the optical axis.
  EgoMotion::Params p;
  p.T_base_rect = cv::Matx44d(0, 0, 1, 0, -1, 0, 0, 0, 0, -1, 0, 1.0, 0, 0, 0, 1);
  EgoMotion ego(kGeom, p);
  Odometry odo;
  odo.add_pose(0, cv::Matx44d::eye());
  cv::Matx44d T = cv::Matx44d::eye();
  T(0, 3) = 0.2;
  odo.add_pose(200'000'000, T);
  const DepthFlowField field = make_field(RigidMotion{}, 0.0, false);
  RelativeFlow rel;
  ego.process(field, &odo, 0, 100'000'000, rel);
  ASSERT_TRUE(rel.has_motion);
  EXPECT_FALSE(rel.estimated);
  EXPECT_NEAR(rel.motion.t[2], -0.1, 1e-9);
  EXPECT_NEAR(rel.motion.t[0], 0.0, 1e-9);
  // The field shows a still rig: a correction of 0.1 m is beyond max_correction_m, so the
  // image does not override odometry.
  EXPECT_TRUE(rel.has_odometry);
  EXPECT_FALSE(rel.refined);
  EXPECT_EQ(rel.correction_m, 0.0);
  // Outside the odometry's span: kOdometry gives nothing, kAuto falls back to the estimate.
  p.source = EgoMotion::Source::kOdometry;
  EgoMotion only(kGeom, p);
  only.process(field, &odo, 0, 300'000'000, rel);
  EXPECT_FALSE(rel.has_motion);
  p.source = EgoMotion::Source::kAuto;
  EgoMotion autom(kGeom, p);
  autom.process(field, &odo, 0, 300'000'000, rel);
  EXPECT_TRUE(rel.has_motion);
  EXPECT_TRUE(rel.estimated);
}

cv::Matx44d to_matx(const RigidMotion& m) {
  cv::Matx44d T = cv::Matx44d::eye();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T(r, c) = m.R(r, c);
    T(r, 3) = m.t[r];
  }
  return T;
}

TEST(EgoMotion, RefinesOdometryByTheShakeItCannotSee) {
  // Odometry: the base drives 17 mm per frame. The camera also shakes: a 0.05 deg tilt and
  // pan that odometry never sees. A block of walkers moves on its own.
  const RigidMotion odo_motion = motion(0.0, {0.0, 0.0, -0.017});
  RigidMotion shake;
  cv::Rodrigues(cv::Vec3d(0.0006, -0.0006, 0.0), shake.R);
  RigidMotion truth;
  truth.R = shake.R * odo_motion.R;
  truth.t = shake.R * odo_motion.t;
  const DepthFlowField field = make_field(truth, 0.001, true);
  // With T_base_rect = I the motion is inv(T_t) T_prev: T_prev = I, T_t = inv(odo_motion).
  Odometry odo;
  odo.add_pose(0, cv::Matx44d::eye());
  odo.add_pose(33'333'333, to_matx(odo_motion).inv());
  for (bool refine : {true, false}) {
    EgoMotion::Params p;
    p.refine_odometry = refine;
    EgoMotion ego(kGeom, p);
    RelativeFlow rel;
    ego.process(field, &odo, 0, 33'333'333, rel);
    ASSERT_TRUE(rel.has_motion);
    EXPECT_TRUE(rel.has_odometry);
    EXPECT_FALSE(rel.estimated);
    EXPECT_LT(cv::norm(rel.odometry_motion.t - odo_motion.t), 1e-9);
    if (!refine) {
      EXPECT_FALSE(rel.refined);
      EXPECT_LT(cv::norm(rel.motion.t - odo_motion.t), 1e-9);
      continue;
    }
    EXPECT_TRUE(rel.refined);
    EXPECT_LT(rotation_angle_deg(rel.motion.R.t() * truth.R), 0.01);
    EXPECT_LT(cv::norm(rel.motion.t - truth.t), 0.0015);
    EXPECT_NEAR(rel.correction_deg, rotation_angle_deg(shake.R), 0.01);
    // Static pixels have (almost) no relative motion after the refinement, walkers keep theirs.
    EXPECT_LT(std::abs(rel.velocity_mps.at<cv::Vec3f>(30, 30)[0]), 0.15f);
    EXPECT_NEAR(rel.velocity_mps.at<cv::Vec3f>(130, 140)[0], 0.05f * 30.f, 0.2f);
  }
}

TEST(Odometry, InterpolatesAndIntegratesTwists) {
  Odometry odo(8);
  cv::Matx44d a = cv::Matx44d::eye(), b = cv::Matx44d::eye();
  b(0, 3) = 1.0;
  odo.add_pose(1'000'000'000, a);
  odo.add_pose(2'000'000'000, b);
  cv::Matx44d T;
  ASSERT_TRUE(odo.pose_at(1'250'000'000, T));
  EXPECT_NEAR(T(0, 3), 0.25, 1e-12);
  EXPECT_FALSE(odo.pose_at(999'999'999, T));
  EXPECT_THROW(odo.add_pose(1'500'000'000, a), InputError);

  // Driving a quarter circle: 1 m/s forward, pi/2 rad/s yaw for 1 s ends at (2/pi, 2/pi).
  Odometry tw(256);
  for (int i = 0; i <= 100; ++i) tw.add_twist(i * 10'000'000LL, {1.0, 0, 0}, {0, 0, CV_PI / 2});
  ASSERT_TRUE(tw.pose_at(1'000'000'000, T));
  EXPECT_NEAR(T(0, 3), 2.0 / CV_PI, 1e-4);
  EXPECT_NEAR(T(1, 3), 2.0 / CV_PI, 1e-4);
  EXPECT_NEAR(T(0, 0), 0.0, 1e-6);
  // The ring keeps the newest samples.
  EXPECT_EQ(tw.size(), 101u);
  for (int i = 0; i < 20; ++i) odo.add_pose(3'000'000'000LL + i, a);
  EXPECT_EQ(odo.size(), 8u);
  EXPECT_FALSE(odo.pose_at(1'500'000'000, T));
}

}  // namespace
}  // namespace stereoflow
