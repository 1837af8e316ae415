#include "daemon/sim/walking_scene.hpp"

#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/rectification.hpp"
#include "daemon/io/sequence.hpp"

namespace stereoflow {
namespace fs = std::filesystem;
namespace {

WalkingSceneParams small(int people = 3) {
  WalkingSceneParams p;
  p.image_size = {160, 120};
  p.focal_px = 120.0;
  p.frames = 4;
  p.people = people;
  p.supersample = 1;
  p.noise_sigma = 0.0;
  return p;
}

TEST(WalkingScene, DeterministicBySeed) {
  WalkingScene a(small()), b(small());
  WalkingSceneParams p = small();
  p.seed = 9;
  WalkingScene c(p);
  cv::Mat la, ra, lb, rb, lc, rc;
  a.render(2, la, ra);
  b.render(2, lb, rb);
  c.render(2, lc, rc);
  EXPECT_EQ(cv::norm(la, lb, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(ra, rb, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(la, lc, cv::NORM_L1), 0.0);
  EXPECT_EQ(a.t_ns(3), b.t_ns(3));
}

TEST(WalkingScene, RealisticThirtyFpsTimestamps) {
  WalkingScene s(small());
  for (int i = 1; i < 4; ++i) {
    const int64_t dt = s.t_ns(i) - s.t_ns(i - 1);
    EXPECT_NEAR(static_cast<double>(dt), 1e9 / 30.0, 1e6);
  }
}

TEST(WalkingScene, IdealRigRectifiesToItself) {
  const StereoCalibration calib = WalkingScene(small()).calibration();
  const Rectifier rect(calib);
  EXPECT_NEAR(rect.focal_px(), 120.0, 1e-6);
  EXPECT_NEAR(rect.baseline_m(), 0.12, 1e-9);
  EXPECT_NEAR(rect.principal_point().x, calib.K1(0, 2), 1e-6);
}

TEST(WalkingScene, TruthDisparityMatchesRightImage) {
  // Warping the right image by the true disparity reproduces the left image (static pixels
  // away from occlusions), which checks renderer and truth against each other.
  WalkingScene s(small());
  cv::Mat l, r;
  s.render(1, l, r);
  WalkingTruth t;
  s.truth(1, t);
  int n = 0, close = 0;
  for (int v = 5; v < 115; ++v)
    for (int u = 30; u < 155; ++u) {
      const float d = t.disparity_px.at<float>(v, u);
      if (d <= 0.f) continue;
      const int ur = static_cast<int>(std::lround(u - d));
      if (ur < 1) continue;
      ++n;
      // The right camera's gain is 0.97.
      close += std::abs(l.at<uint8_t>(v, u) - r.at<uint8_t>(v, ur) / 0.97) < 25.0;
    }
  EXPECT_GT(n, 10000);
  EXPECT_GT(close, n * 8 / 10);
}

TEST(WalkingScene, TruthFlowMatchesPreviousImage) {
  // The previous image sampled along the true backward flow resembles the current one much
  // better than the previous image itself does (fine texture aliases at this size, so the
  // check is relative; a fast-turning rig makes the motion several pixels).
  WalkingSceneParams p = small();
  p.robot_speed_mps = 2.0;
  p.robot_yaw_rate_radps = 1.5;
  p.supersample = 2;
  WalkingScene s(p);
  cv::Mat l0, r0, l1, r1;
  s.render(0, l0, r0);
  s.render(1, l1, r1);
  WalkingTruth t;
  s.truth(1, t);
  cv::Mat map(t.flow_px.size(), CV_32FC2), warped;
  for (int v = 0; v < 120; ++v)
    for (int u = 0; u < 160; ++u)
      map.at<cv::Vec2f>(v, u) = t.flow_px.at<cv::Vec2f>(v, u) + cv::Vec2f(u, v);
  cv::remap(l0, warped, map, cv::noArray(), cv::INTER_LINEAR);
  double err_warp = 0, err_still = 0;
  int n = 0, person_px = 0;
  for (int v = 0; v < 120; ++v)
    for (int u = 0; u < 160; ++u) {
      if (!t.flow_valid.at<uint8_t>(v, u)) continue;
      ++n;
      err_warp += std::abs(l1.at<uint8_t>(v, u) - warped.at<uint8_t>(v, u));
      err_still += std::abs(l1.at<uint8_t>(v, u) - l0.at<uint8_t>(v, u));
      person_px += t.ids.at<uint8_t>(v, u) > 0;
      // D2 is the disparity at t-1 of the same point: close to, not equal to, the one at t.
      EXPECT_NEAR(t.prev_disparity_px.at<float>(v, u), t.disparity_px.at<float>(v, u), 1.0f);
    }
  EXPECT_GT(n, 15000);
  EXPECT_LT(err_warp, 0.6 * err_still);
  EXPECT_GT(person_px, 100);
}

// Camera shake turns the camera on its mount: the base (the odometry) does not move with it,
// the image shift has the configured RMS, and the truth flow follows the shaken camera.
TEST(WalkingScene, VibrationShakesTheCameraNotTheBase) {
  WalkingSceneParams p = small();
  const WalkingScene rigid(p);
  p.vibration_px = 0.5;
  const WalkingScene shaking(p);
  double sum2 = 0;
  int n = 0;
  for (int i = 0; i < 300; ++i) {
    const double t = i * 0.0071;
    EXPECT_EQ(rigid.T_mount_camera(t), cv::Matx44d::eye());
    EXPECT_EQ(shaking.T_world_base(t), rigid.T_world_base(t));
    const cv::Matx44d M = shaking.T_mount_camera(t);
    // Pan and tilt: the shift of the image centre in px (small angles).
    sum2 += std::pow(M(0, 2) * p.focal_px, 2) + std::pow(M(1, 2) * p.focal_px, 2);
    n += 2;
  }
  EXPECT_NEAR(std::sqrt(sum2 / n), 0.5, 0.2);
  // The truth flow between two shaken frames is not the rigid rig's, and it maps the image.
  WalkingTruth a, b;
  rigid.truth(1, a);
  shaking.truth(1, b);
  EXPECT_GT(cv::norm(a.flow_px, b.flow_px, cv::NORM_INF), 0.05);
}

TEST(WalkingScene, PeopleWalkAndOneCrossesInFront) {
  WalkingSceneParams p = small();
  p.frames = 90;
  WalkingScene s(p);
  const auto first = s.people_truth(0, cv::Mat());
  const auto last = s.people_truth(89, cv::Mat());
  ASSERT_EQ(first.size(), 3u);
  // Person 1 crosses the robot's path within 5 m: lateral camera x changes sign.
  EXPECT_LT(first[0].position_camera[0] * last[0].position_camera[0], 0.0);
  EXPECT_LT(first[0].position_camera[2], 5.0);
  for (const auto& pt : first) EXPECT_GT(cv::norm(pt.velocity_world), 0.5);
  // The rig moves as configured.
  const cv::Matx44d T = s.T_world_base(2.0);
  EXPECT_NEAR(std::hypot(T(0, 3), T(1, 3)), 1.0, 0.01);
}

TEST(WalkingScene, StaticVariantHasNobody) {
  WalkingScene s(small(0));
  WalkingTruth t;
  s.truth(1, t);
  EXPECT_EQ(cv::countNonZero(t.ids), 0);
  EXPECT_TRUE(s.people_truth(1, t.ids).empty());
  EXPECT_THROW(WalkingScene{small(4)}, InputError);
}

TEST(WalkingScene, WritesSequenceWithTruth) {
  const fs::path dir =
      fs::temp_directory_path() / ("stereoflow_walking_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  WalkingScene s(small());
  write_walking_sequence(s, dir);
  const Sequence seq = open_sequence(dir);
  EXPECT_EQ(seq.frames.size(), 4u);
  for (const char* f :
       {"truth_rig.csv", "odometry.csv", "truth_objects.csv", "scene.yaml", "truth_disp/000003.png",
        "truth_disp_prev/000003.png", "truth_flow/000003.png", "truth_ids/000003.png"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  // Codecs round-trip within their quantisation.
  WalkingTruth t;
  s.truth(2, t);
  cv::Mat d, f, v;
  read_disparity_png(dir / "truth_disp/000002.png", d);
  read_flow_png(dir / "truth_flow/000002.png", f, v);
  EXPECT_LT(cv::norm(d, t.disparity_px, cv::NORM_INF), 1.0 / 256 + 1e-6);
  EXPECT_EQ(cv::norm(v, t.flow_valid, cv::NORM_INF), 0.0);
  cv::Mat fd = f - t.flow_px;
  fd.setTo(0, v == 0);
  EXPECT_LT(cv::norm(fd, cv::NORM_INF), 1.0 / 64 + 1e-6);
  fs::remove_all(dir);
}

// The family's surfaces: the poster is one flat shade wherever it is hit, the striped wall
// repeats with its 0.25 m period, and without them both walls carry the room's texture.
TEST(WalkingScene, PosterIsFlatAndStripesRepeat) {
  WalkingSceneParams p = small(0);
  p.untextured_poster = true;
  p.repetitive_wall = true;
  const WalkingScene with(p), without(small(0));
  const cv::Vec3d eye(0.0, 0.0, 1.5);
  auto shade = [&](const WalkingScene& s, double x, double y, double z) {
    const cv::Vec3d d = cv::normalize(cv::Vec3d(x, y, z) - eye);
    return s.cast(eye, d, 0.0, true).shade;
  };
  // Left wall (y = 4): the poster.
  EXPECT_FLOAT_EQ(shade(with, 4.0, 4.0, 1.0), shade(with, 7.3, 4.0, 2.0));
  EXPECT_NE(shade(without, 4.0, 4.0, 1.0), shade(without, 7.3, 4.0, 2.0));
  // Right wall (y = -4): stripes, the same a period apart, different half a period apart.
  EXPECT_NEAR(shade(with, 5.0625, -4.0, 1.0), shade(with, 5.3125, -4.0, 2.0), 1e-4);
  EXPECT_GT(std::fabs(shade(with, 5.0625, -4.0, 1.0) - shade(with, 5.1875, -4.0, 1.0)), 0.3);
}

// The reported odometry lags by its latency and scatters by its noise around the true base
// pose; without either it is the true pose.
TEST(WalkingScene, ReportedOdometryHasItsNoiseAndLatency) {
  WalkingSceneParams p = small(0);
  p.frames = 200;
  const WalkingScene exact(p);
  EXPECT_EQ(cv::norm(exact.reported_odometry(7) - exact.T_world_base(exact.time_s(7))), 0.0);
  p.odometry_latency_s = 0.05;
  const WalkingScene late(p);
  EXPECT_LT(cv::norm(late.reported_odometry(7) - late.T_world_base(late.time_s(7) - 0.05)), 1e-12);
  p.odometry_noise_m = 0.003;
  p.odometry_latency_s = 0.0;
  const WalkingScene noisy(p);
  double sum2 = 0.0;
  for (int i = 0; i < p.frames; ++i) {
    const cv::Matx44d e = noisy.reported_odometry(i) - noisy.T_world_base(noisy.time_s(i));
    sum2 += e(0, 3) * e(0, 3);
  }
  const double rms = std::sqrt(sum2 / p.frames);
  EXPECT_GT(rms, 0.002);
  EXPECT_LT(rms, 0.004);
}

// An accelerating base ramps its speed up to the limit and drives on at it; a braking one stops
// after v0^2 / 2|a| and stands; with acceleration the odometry's latency changes the reported
// motion between two frames (with a constant twist it only shifts the poses).
TEST(WalkingScene, AcceleratingBaseRampsItsSpeedAndBrakesToAStop) {
  WalkingSceneParams p = small(0);
  p.robot_speed_mps = 0.5;
  p.robot_yaw_rate_radps = 0.06;
  p.robot_accel_mps2 = 0.6;
  p.robot_max_speed_mps = 1.0;
  const WalkingScene fast(p);
  auto position = [](const WalkingScene& s, double t) {
    const cv::Matx44d T = s.T_world_base(t);
    return cv::Vec3d(T(0, 3), T(1, 3), T(2, 3));
  };
  auto speed = [&](const WalkingScene& s, double t) {
    return cv::norm(position(s, t + 1e-4) - position(s, t - 1e-4)) / 2e-4;
  };
  EXPECT_NEAR(speed(fast, 0.0), 0.5, 1e-6);
  EXPECT_NEAR(speed(fast, 0.25), 0.65, 1e-6);
  EXPECT_NEAR(speed(fast, 0.8), 0.98, 1e-6);
  EXPECT_NEAR(speed(fast, 0.9), 1.0, 1e-6);  // the limit is reached at 5/6 s
  EXPECT_NEAR(speed(fast, 3.0), 1.0, 1e-6);
  EXPECT_NEAR(speed(fast, -0.05), 0.47, 1e-6);  // odometry's latency reaches before t = 0
  // The heading turns at the yaw rate throughout, continuous where the limit is reached.
  const cv::Matx44d T3 = fast.T_world_base(3.0);
  EXPECT_NEAR(std::atan2(T3(1, 0), T3(0, 0)), 0.18, 1e-9);
  EXPECT_LT(cv::norm(position(fast, 5.0 / 6.0 + 1e-9) - position(fast, 5.0 / 6.0 - 1e-9)), 1e-8);

  p.robot_yaw_rate_radps = 0.0;
  p.robot_accel_mps2 = -1.0;
  const WalkingScene braking(p);
  EXPECT_NEAR(speed(braking, 0.25), 0.25, 1e-6);
  EXPECT_NEAR(position(braking, 0.6)[0], 0.125, 1e-9);
  EXPECT_EQ(position(braking, 0.6), position(braking, 2.0));

  p.robot_yaw_rate_radps = 0.06;
  p.robot_accel_mps2 = 0.6;
  p.odometry_latency_s = 0.05;
  const WalkingScene late(p);
  const int i = 10;
  auto step = [](const cv::Matx44d& a, const cv::Matx44d& b) {
    return std::hypot(b(0, 3) - a(0, 3), b(1, 3) - a(1, 3));
  };
  const double reported = step(late.reported_odometry(i), late.reported_odometry(i + 1));
  const double truth =
      step(late.T_world_base(late.time_s(i)), late.T_world_base(late.time_s(i + 1)));
  const double dt = late.time_s(i + 1) - late.time_s(i);
  EXPECT_NEAR(truth - reported, 0.6 * 0.05 * dt, 1e-5);  // a * latency * dt
  EXPECT_THROW(
      {
        WalkingSceneParams bad = small(0);
        bad.robot_speed_mps = 2.0;
        bad.robot_max_speed_mps = 1.5;
        bad.robot_accel_mps2 = 0.5;
        WalkingScene s(bad);
      },
      InputError);
}

// Family members repeat by seed; the kind cycles with the seed; shake and the surfaces vary.
TEST(WalkingScene, FamilyMembersComeFromTheirSeed) {
  const WalkingSceneParams a = walking_family_member(1003, 20), b = walking_family_member(1003, 20);
  EXPECT_EQ(a.vibration_px, b.vibration_px);
  EXPECT_EQ(a.odometry_latency_s, b.odometry_latency_s);
  EXPECT_EQ(a.frames, 20);
  int posters = 0, people_members = 0, accelerating = 0;
  for (uint32_t seed = 0; seed < 30; ++seed) {
    const WalkingSceneParams m = walking_family_member(seed, 10);
    const WalkingFamilyKind kind = walking_family_kind(seed);
    EXPECT_EQ(static_cast<uint32_t>(kind), seed % 3);
    EXPECT_EQ(m.people > 0, kind == WalkingFamilyKind::kPeople) << seed;
    EXPECT_EQ(m.robot_speed_mps == 0.0, kind == WalkingFamilyKind::kStatic) << seed;
    if (kind == WalkingFamilyKind::kStatic) {
      EXPECT_EQ(m.robot_accel_mps2, 0.0) << seed;
    }
    EXPECT_LE(std::fabs(m.robot_accel_mps2), 0.8);
    accelerating += m.robot_accel_mps2 != 0.0;
    EXPECT_GE(m.vibration_px, 0.0);
    EXPECT_LE(m.vibration_px, 0.5);
    posters += m.untextured_poster;
    people_members += m.people > 0;
  }
  EXPECT_GT(posters, 5);
  EXPECT_LT(posters, 25);
  EXPECT_EQ(people_members, 10);
  EXPECT_GT(accelerating, 3);  // half of the 20 moving members, about
  EXPECT_LT(accelerating, 17);
}

}  // namespace
}  // namespace stereoflow
