// Stream speed from the texture: a stream whose texture moves along the fitted curve at a known
// ratio of the fit's speed gives that ratio back; a texture-free stream is unmeasured; the
// reported speed stays the fit's unless speed_from_texture is set; the rate is pi/4 d^2 v.
#include "daemon/core/stream_speed.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "daemon/core/rectification.hpp"

namespace stereoflow {
namespace {

constexpr double kG = 9.81;
constexpr double kDt = 1.0 / 60;

// An ideal rig (rectification the identity) 0.4 m in front of the stream, looking along +y.
StereoCalibration rig() {
  StereoCalibration c;
  c.image_size = {640, 480};
  c.K1 = cv::Matx33d(400, 0, 319.5, 0, 400, 239.5, 0, 0, 1);
  c.K2 = c.K1;
  c.T = cv::Vec3d(-0.096, 0, 0);
  c.T_world_camera = cv::Matx44d(1, 0, 0, 0,      //
                                 0, 0, 1, -0.40,  //
                                 0, -1, 0, 0.15,  //
                                 0, 0, 0, 1);
  return c;
}

// The fit of a stream leaving (0, 0, 0.22) horizontally along +x at 0.25 m/s, seen down to
// z = 0.09.
StreamFit fitted_stream() {
  StreamFit f;
  f.status = StreamFitStatus::kBallistic;
  f.origin = {0, 0, 0};
  f.direction = {1, 0, 0};
  f.horizontal_speed_mps = 0.25;
  f.c0 = 0.22;
  f.c1 = 0;
  f.c2 = -kG / (2 * 0.25 * 0.25);
  f.exit_travel_m = 0;
  f.end_travel_m = std::sqrt(0.13 / -f.c2);
  return f;
}

// Gray level of the material that left the spout at time e: a few incommensurate waves.
double texture(double e) {
  return 128 + 40 * std::sin(2 * CV_PI * 37 * e) + 30 * std::sin(2 * CV_PI * 61 * e + 1) +
         20 * std::sin(2 * CV_PI * 97 * e + 2);
}

// The left rectified frame at time t: a plain background and the stream, 5 px wide, whose
// material moves along the fitted curve at `ratio` times the fit's speed (at fitted flight
// time tau it left at t - tau / ratio). ratio 0: a texture-free stream.
cv::Mat frame(const Rectifier& rect, const StereoCalibration& c, const StreamFit& f, double t,
              double ratio) {
  cv::Mat g(c.image_size, CV_8UC1, cv::Scalar(60));
  cv::Mat nearest(c.image_size, CV_32F,
                  cv::Scalar(1e9));  // each pixel takes its nearest curve point
  const cv::Matx34d PT = rect.P1() * (rect.T_camera_rectified().inv() * c.T_world_camera.inv());
  const double tau_end = (f.end_travel_m - f.exit_travel_m) / f.horizontal_speed_mps;
  for (double tau = 0; tau <= tau_end; tau += 2e-4) {
    const cv::Vec3d X = f.point_at(f.horizontal_speed_mps * tau);
    const cv::Vec3d x = PT * cv::Vec4d(X[0], X[1], X[2], 1.0);
    const double u = x[0] / x[2], v = x[1] / x[2];
    const uint8_t value = cv::saturate_cast<uint8_t>(ratio > 0 ? texture(t - tau / ratio) : 200.0);
    for (int dv = -3; dv <= 3; ++dv)
      for (int du = -3; du <= 3; ++du) {
        const int pu = static_cast<int>(std::lround(u)) + du,
                  pv = static_cast<int>(std::lround(v)) + dv;
        const float dist = static_cast<float>(std::hypot(pu - u, pv - v));
        if (dist <= 2.5f && dist < nearest.at<float>(pv, pu)) {
          nearest.at<float>(pv, pu) = dist;
          g.at<uint8_t>(pv, pu) = value;
        }
      }
  }
  return g;
}

// Two frames 1/60 s apart through `speed`; `d` holds the second's result.
void two_frames(StreamSpeed& speed, const Rectifier& rect, const StereoCalibration& c,
                const StreamFit& f, double ratio, FlowDynamics& d) {
  const int64_t t0 = 1'000'000'000, t1 = t0 + static_cast<int64_t>(kDt * 1e9);
  speed.process(f, frame(rect, c, f, t0 * 1e-9, ratio), t0, c.T_world_camera, 0.005, d);
  EXPECT_FALSE(d.texture_measured) << "no previous frame yet";
  speed.process(f, frame(rect, c, f, t1 * 1e-9, ratio), t1, c.T_world_camera, 0.005, d);
}

TEST(StreamSpeed, TextureMovingAlongTheCurveGivesItsSpeedRatio) {
  const StereoCalibration c = rig();
  const Rectifier rect(c);
  const StreamFit f = fitted_stream();
  // 1.37 and 0.73 lie between the coarse search's ratios.
  for (double ratio : {1.0, 1.37, 0.73}) {
    StreamSpeed speed(rect);
    FlowDynamics d;
    two_frames(speed, rect, c, f, ratio, d);
    ASSERT_TRUE(d.texture_measured) << ratio;
    EXPECT_NEAR(d.texture_speed_ratio, ratio, 0.02) << ratio;
    EXPECT_GT(d.texture_score, 0.9) << ratio;
    // Off by default: the reported speed is the fit's at the lowest inlier.
    EXPECT_EQ(d.speed_source, StreamSpeedSource::kBallistic);
    const double v_fit = cv::norm(f.velocity_at(f.end_travel_m));
    EXPECT_NEAR(d.flow_speed_mps, v_fit, 1e-9);
    ASSERT_TRUE(d.rate_valid);
    EXPECT_NEAR(d.rate_m3ps, 0.25 * CV_PI * 0.005 * 0.005 * v_fit, 1e-12);
  }
}

TEST(StreamSpeed, SpeedFromTextureReportsTheMeasuredSpeed) {
  const StereoCalibration c = rig();
  const Rectifier rect(c);
  const StreamFit f = fitted_stream();
  StreamSpeed::Params p;
  p.speed_from_texture = true;
  StreamSpeed speed(rect, p);
  FlowDynamics d;
  two_frames(speed, rect, c, f, 1.37, d);
  ASSERT_TRUE(d.texture_measured);
  EXPECT_EQ(d.speed_source, StreamSpeedSource::kTexture);
  EXPECT_NEAR(d.flow_speed_mps, 1.37 * cv::norm(f.velocity_at(f.end_travel_m)),
              0.02 * d.flow_speed_mps);
}

TEST(StreamSpeed, TextureFreeStreamIsUnmeasured) {
  const StereoCalibration c = rig();
  const Rectifier rect(c);
  const StreamFit f = fitted_stream();
  StreamSpeed speed(rect);
  FlowDynamics d;
  two_frames(speed, rect, c, f, 0, d);
  EXPECT_FALSE(d.texture_measured);
  EXPECT_EQ(d.speed_source, StreamSpeedSource::kBallistic);
  EXPECT_GT(d.flow_speed_mps, 0.0);
}

}  // namespace
}  // namespace stereoflow
