// Stream model: a ballistic fit of noisy stream points with outliers gives back the exit
// velocity and the landing point; a vertical stream; too short to fit; a cloud that is no
// stream; landing inside / outside a fitted opening.
#include "daemon/core/stream_model.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace stereoflow {
namespace {

constexpr double kG = 9.81;

struct Stream {
  cv::Vec3d S{0.02, -0.01, 0.22};
  cv::Vec3d v0{0.25 * std::cos(1.0), 0.25 * std::sin(1.0), -0.05};
  double z_end = 0.09;  // lowest visible point
  double z_top = 1e9;   // highest visible point (the top may be hidden)
  int n = 400;
  double noise_m = 0.0015;  // per axis
  double radius_m = 0.002;  // points spread over the stream's section
  double outliers = 0.2;    // share of points replaced by clutter
  unsigned seed = 1;
  // Stereo's range error: extra noise along the ray from this camera centre.
  cv::Vec3d camera{-0.6, -0.25, 0.22};
  double range_noise_m = 0;

  double fall_time(double z) const {
    const double dz = S[2] - z;
    return (v0[2] + std::sqrt(v0[2] * v0[2] + 2 * kG * dz)) / kG;
  }
  cv::Vec3d at(double t) const { return S + v0 * t + cv::Vec3d(0, 0, -0.5 * kG * t * t); }
  cv::Vec3d landing(double z) const { return at(fall_time(z)); }

  std::vector<cv::Point3f> points() const {
    std::mt19937 rng(seed);
    std::normal_distribution<double> gauss(0, 1);
    std::uniform_real_distribution<double> uni(0, 1);
    const double t0 = z_top < S[2] ? fall_time(z_top) : 0.0, t1 = fall_time(z_end);
    std::vector<cv::Point3f> out;
    const cv::Vec3d lo = at(t1) - cv::Vec3d(0.05, 0.05, 0.0), hi = S + cv::Vec3d(0.05, 0.05, 0.02);
    for (int i = 0; i < n; ++i) {
      cv::Vec3d p;
      if (uni(rng) < outliers) {
        for (int k = 0; k < 3; ++k) p[k] = lo[k] + (hi[k] - lo[k]) * uni(rng);
      } else {
        // Even in height (as stereo rows are), not in time.
        const double z = at(t0)[2] - (at(t0)[2] - z_end) * uni(rng);
        p = at(fall_time(z));
        const double a = 2 * CV_PI * uni(rng), r = radius_m * std::sqrt(uni(rng));
        p += cv::Vec3d(r * std::cos(a), r * std::sin(a), 0);
        for (int k = 0; k < 3; ++k) p[k] += noise_m * gauss(rng);
        p += range_noise_m * gauss(rng) * cv::normalize(p - camera);
      }
      out.emplace_back(static_cast<float>(p[0]), static_cast<float>(p[1]),
                       static_cast<float>(p[2]));
    }
    return out;
  }
};

StreamModel model_with_plane(double z) {
  StreamModel::Params p;
  p.history_updates = 0;
  StreamModel m(p);
  m.set_landing_plane({{0, 0, z}, {0, 0, 1}});
  return m;
}

double hdist(const cv::Vec3d& a, const cv::Vec3d& b) {
  return std::hypot(a[0] - b[0], a[1] - b[1]);
}

TEST(StreamModel, ParabolaWithNoiseAndOutliersGivesExitVelocityAndLanding) {
  for (unsigned seed = 1; seed <= 5; ++seed) {
    Stream s;
    s.seed = seed;
    StreamModel m = model_with_plane(0.09);
    StreamFit f;
    m.update(s.points(), 1000, f);
    ASSERT_EQ(f.status, StreamFitStatus::kBallistic) << "seed " << seed;
    const double vh = std::hypot(s.v0[0], s.v0[1]);
    EXPECT_NEAR(f.horizontal_speed_mps, vh, 0.05 * vh) << seed;
    EXPECT_GT(f.inlier_share, 0.65) << seed;
    EXPECT_LT(f.residual_rms_m, 0.004) << seed;
    // Direction of travel within 3 degrees.
    const double cosang = f.direction.dot(cv::Vec3d(s.v0[0], s.v0[1], 0) / vh);
    EXPECT_GT(cosang, std::cos(3 * CV_PI / 180)) << seed;
    // The exit is the top of the points, the spout here.
    EXPECT_LT(cv::norm(f.exit_point - s.S), 0.006) << seed;
    EXPECT_NEAR(f.exit_speed_mps, cv::norm(s.v0), 0.1 * cv::norm(s.v0)) << seed;
    ASSERT_TRUE(f.landing_valid);
    const cv::Vec3d L = s.landing(0.09);
    EXPECT_LT(hdist(f.landing_point, L), 0.003) << seed;
    EXPECT_NEAR(f.landing_point[2], 0.09, 1e-9);
    EXPECT_GT(f.landing_sigma_m, 0.0);
    EXPECT_LT(f.landing_sigma_m, 0.005);
    EXPECT_FALSE(f.landing_extrapolated);
    const double t_fall = s.fall_time(0.09);
    EXPECT_NEAR(f.fall_time_s, t_fall, 0.1 * t_fall) << seed;
    const double v_land = cv::norm(s.v0 + cv::Vec3d(0, 0, -kG * t_fall));
    EXPECT_NEAR(f.landing_speed_mps, v_land, 0.05 * v_land) << seed;
  }
}

TEST(StreamModel, HiddenTopWithKnownSpoutGivesTheExitVelocity) {
  Stream s;
  s.z_top = 0.16;  // the top 6 cm hidden (the container's exclusion, a planner's cone)
  StreamModel m = model_with_plane(0.09);
  StreamFit f;
  m.update(s.points(), 1000, f);
  ASSERT_EQ(f.status, StreamFitStatus::kBallistic);
  // Without the spout the exit is the apex of a curve fitted to the lower 7 cm only.
  EXPECT_FALSE(f.exit_from_spout);
  m.set_exit_point(s.S);
  m.update(s.points(), 2000, f);
  ASSERT_EQ(f.status, StreamFitStatus::kBallistic);
  EXPECT_TRUE(f.exit_from_spout);
  EXPECT_NEAR(f.exit_speed_mps, cv::norm(s.v0), 0.1 * cv::norm(s.v0));
  EXPECT_LT(hdist(f.exit_point, s.S), 0.006);
  EXPECT_LT(hdist(f.landing_point, s.landing(0.09)), 0.003);
}

TEST(StreamModel, MovingExitIsTrackedAndTheParcelLeavingNowLandsAhead) {
  // The container moves at 0.1 m/s across the pour: the visible locus is the parabola of the
  // velocity relative to the container from today's exit; the parcel leaving now also carries
  // the container's velocity.
  const cv::Vec3d vs(0.1, 0, 0);
  StreamModel m = model_with_plane(0.09);
  StreamFit f;
  Stream s;
  for (int k = 0; k < 7; ++k) {
    s = Stream{};
    s.seed = static_cast<unsigned>(k + 1);
    s.S += vs * (k / 60.0);
    m.update(s.points(), static_cast<int64_t>(k * 1e9 / 60.0), f);
  }
  ASSERT_EQ(f.status, StreamFitStatus::kBallistic);
  ASSERT_TRUE(f.exit_motion_known);
  EXPECT_LT(cv::norm(f.exit_motion - vs), 0.04);
  ASSERT_TRUE(f.landing_valid);
  EXPECT_LT(hdist(f.crossing_point, s.landing(0.09)), 0.003);  // the locus, as if at rest
  Stream now = s;
  now.v0 += vs;  // the parcel leaving now
  EXPECT_LT(hdist(f.landing_point, now.landing(0.09)), 0.006);
  EXPECT_GT(hdist(f.landing_point, f.crossing_point), 0.01);  // 16 mm ahead
  EXPECT_NEAR(f.exit_velocity[0], vs[0] + s.v0[0], 0.04);
}

TEST(StreamModel, RangeErrorAlongTheViewingRaysIsDiscounted) {
  // Stereo knows a point's range worse than its position across the ray (about range /
  // baseline times worse): 6 mm of range noise, 0.5 mm across, the camera beside the pour.
  // Counted isotropically most points lie farther than the inlier distance from the stream;
  // with the viewpoint the fit takes them and the landing holds.
  int isotropic_ballistic = 0;
  for (unsigned seed = 1; seed <= 5; ++seed) {
    Stream s;
    s.seed = seed;
    s.noise_m = 0.0005;
    s.range_noise_m = 0.006;
    s.camera = {0.6, -0.3, 0.22};  // beside the pour, 0.6 m away
    StreamModel iso = model_with_plane(0.09), aniso = model_with_plane(0.09);
    aniso.set_viewpoint(s.camera, 0.08);
    StreamFit fi, fa;
    iso.update(s.points(), 1000, fi);
    aniso.update(s.points(), 1000, fa);
    if (fi.status == StreamFitStatus::kBallistic) ++isotropic_ballistic;
    ASSERT_EQ(fa.status, StreamFitStatus::kBallistic) << "seed " << seed;
    EXPECT_GT(fa.inlier_share, 0.7) << seed;
    ASSERT_TRUE(fa.landing_valid) << seed;
    EXPECT_LT(hdist(fa.crossing_point, s.landing(0.09)), 0.002) << seed;
    const double vh = std::hypot(s.v0[0], s.v0[1]);
    EXPECT_NEAR(fa.horizontal_speed_mps, vh, 0.05 * vh) << seed;
  }
  EXPECT_LE(isotropic_ballistic, 1);
}

TEST(StreamModel, KnownSpoutsMotionFollowsAStartWithinThreeUpdates) {
  // The spout's positions are exact (the container's pose): still for four updates, then
  // moving at 0.1 m/s. Two updates after the start the motion is the new one; the slope over
  // the fitted exits' longer window would still be about half of it.
  const cv::Vec3d vs(0.1, 0, 0);
  StreamModel m = model_with_plane(0.09);
  StreamFit f;
  for (int k = 0; k <= 6; ++k) {
    Stream s;
    s.seed = static_cast<unsigned>(k + 1);
    s.S += vs * (std::max(0, k - 3) / 60.0);
    m.set_exit_point(s.S);
    m.update(s.points(), static_cast<int64_t>(k * 1e9 / 60.0), f);
  }
  ASSERT_EQ(f.status, StreamFitStatus::kBallistic);
  ASSERT_TRUE(f.exit_motion_known);
  EXPECT_LT(cv::norm(f.exit_motion - vs), 0.005);
}

TEST(StreamModel, SpoutOnAPlannersConeAxisKeepsTheLanding) {
  // A planner's cone from the spout along the chord, its apex 2 cm upstream of the spout on
  // the axis, the top 4 cm of the stream hidden: the exit is on the axis, the landing holds.
  for (unsigned seed = 1; seed <= 5; ++seed) {
    Stream s;
    s.seed = seed;
    s.z_top = 0.18;
    const cv::Vec3d axis = cv::normalize(s.landing(0.09) - s.S);
    StreamModel m = model_with_plane(0.09);
    m.set_exit_line(s.S - 0.02 * axis, axis);
    StreamFit f;
    m.update(s.points(), 1000, f);
    ASSERT_EQ(f.status, StreamFitStatus::kBallistic) << seed;
    EXPECT_TRUE(f.exit_from_spout);
    EXPECT_LT(hdist(f.landing_point, s.landing(0.09)), 0.003) << seed;
  }
}

TEST(StreamModel, SpoutOnAPlannersConeAxisIsTrackedOverTheLongerWindow) {
  // The planner resends its cone every 0.1 s while the container moves at 0.1 m/s: the apex
  // is a staircase. The exit's motion is the slope over the fitted exits' 0.1 s window; the
  // same staircase as an exact spout (35 ms window) reads no motion between requests.
  const cv::Vec3d vs(0.1, 0, 0);
  const Stream s0;
  const cv::Vec3d axis = cv::normalize(s0.landing(0.09) - s0.S);
  for (const bool as_line : {true, false}) {
    StreamModel m = model_with_plane(0.09);
    StreamFit f;
    Stream s;
    for (int k = 0; k <= 16; ++k) {  // 0 .. 0.267 s, the last request at 0.2 s
      const double t = k / 60.0, t_request = 0.1 * std::floor(t / 0.1 + 1e-9);
      s = Stream{};
      s.seed = static_cast<unsigned>(k + 1);
      s.S += vs * t;
      const cv::Vec3d spout_then = s0.S + vs * t_request;
      if (as_line) {
        m.set_exit_line(spout_then - 0.02 * axis, axis);
      } else {
        m.set_exit_point(spout_then);
      }
      m.update(s.points(), static_cast<int64_t>(t * 1e9), f);
    }
    ASSERT_EQ(f.status, StreamFitStatus::kBallistic);
    ASSERT_TRUE(f.exit_motion_known);
    if (as_line) {
      EXPECT_LT(cv::norm(f.exit_motion - vs), 0.04);
      Stream now = s;
      now.v0 += vs;
      EXPECT_LT(hdist(f.landing_point, now.landing(0.09)), 0.006);
    } else {
      EXPECT_LT(cv::norm(f.exit_motion), 0.01);
    }
  }
}

TEST(StreamModel, LandingBelowThePointsIsExtrapolated) {
  Stream s;
  s.z_end = 0.12;
  StreamModel m = model_with_plane(0.09);
  StreamFit f;
  m.update(s.points(), 1000, f);
  ASSERT_EQ(f.status, StreamFitStatus::kBallistic);
  ASSERT_TRUE(f.landing_valid);
  EXPECT_TRUE(f.landing_extrapolated);
  EXPECT_LT(hdist(f.landing_point, s.landing(0.09)), 0.005);
}

TEST(StreamModel, VerticalStreamIsALine) {
  Stream s;
  s.v0 = {0.0, 0.0, -0.3};
  StreamModel m = model_with_plane(0.09);
  StreamFit f;
  m.update(s.points(), 1000, f);
  ASSERT_EQ(f.status, StreamFitStatus::kVertical);
  EXPECT_EQ(f.horizontal_speed_mps, 0.0);
  ASSERT_TRUE(f.landing_valid);
  EXPECT_LT(hdist(f.landing_point, s.S), 0.0015);
  EXPECT_NEAR(f.landing_point[2], 0.09, 1e-9);
  EXPECT_GT(f.inlier_share, 0.7);
  EXPECT_LT(f.landing_sigma_m, 0.002);
}

TEST(StreamModel, TooShortOrTooFewPointsSaysSo) {
  StreamModel m = model_with_plane(0.09);
  StreamFit f;
  m.update({}, 1000, f);
  EXPECT_EQ(f.status, StreamFitStatus::kNoPoints);
  EXPECT_FALSE(f.landing_valid);
  Stream s;
  s.z_end = 0.205;  // 1.5 cm of fall
  m.update(s.points(), 2000, f);
  EXPECT_EQ(f.status, StreamFitStatus::kTooShort);
  EXPECT_FALSE(f.landing_valid);
  EXPECT_LT(f.height_span_m, 0.03);
  Stream few;
  few.n = 12;
  m.reset();
  m.update(few.points(), 3000, f);
  EXPECT_EQ(f.status, StreamFitStatus::kTooShort);
  EXPECT_FALSE(f.fitted());
}

TEST(StreamModel, CloudThatIsNoStreamIsNotBallistic) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> uni(-0.05, 0.05);
  std::vector<cv::Point3f> pts;
  for (int i = 0; i < 400; ++i)
    pts.emplace_back(static_cast<float>(uni(rng)), static_cast<float>(uni(rng)),
                     static_cast<float>(0.15 + uni(rng)));
  StreamModel m = model_with_plane(0.09);
  StreamFit f;
  m.update(pts, 1000, f);
  EXPECT_EQ(f.status, StreamFitStatus::kNotBallistic);
  EXPECT_FALSE(f.landing_valid);
  EXPECT_LT(f.inlier_share, 0.5);
}

TEST(StreamModel, HistoryJoinsRecentUpdatesOnly) {
  StreamModel::Params p;
  p.history_updates = 2;
  p.history_max_age_s = 0.05;
  p.max_fit_points = 600;  // 200 per update: none thinned
  StreamModel m(p);
  Stream s;
  s.n = 200;
  StreamFit f;
  m.update(s.points(), 0, f);
  EXPECT_EQ(f.n_points, 200);
  m.update(s.points(), 16'000'000, f);
  EXPECT_EQ(f.n_points, 400);
  m.update(s.points(), 32'000'000, f);
  EXPECT_EQ(f.n_points, 600);
  m.update(s.points(), 48'000'000, f);  // three slots: the oldest is replaced
  EXPECT_EQ(f.n_points, 600);
  m.update(s.points(), 200'000'000, f);  // the others are too old
  EXPECT_EQ(f.n_points, 200);
}

TEST(StreamModel, ThinningKeepsEveryHeightBandsShareWhateverTheOrder) {
  // Stereo hands points over row by row: an order with a period. Here the points alternate
  // between the upper and the lower half of the stream, and a quarter is kept: an even
  // stride over this order would keep the upper half only.
  std::vector<cv::Point3f> in;
  for (int k = 0; k < 600; ++k) {
    const float f = static_cast<float>(k) / 600.0f;
    in.emplace_back(0.0f, 0.001f * k, 0.155f + 0.065f * f);
    in.emplace_back(0.0f, 0.001f * k, 0.09f + 0.065f * f);
  }
  std::vector<cv::Point3f> out;
  out.reserve(300);
  thin_by_height(in, 300, out);
  ASSERT_EQ(out.size(), 300u);
  // Each eighth of the height keeps an eighth of the points.
  int eighth[8] = {};
  for (const cv::Point3f& p : out)
    ++eighth[std::min(7, static_cast<int>((p.z - 0.09f) / 0.13f * 8))];
  for (int b = 0; b < 8; ++b) EXPECT_NEAR(eighth[b], 300 / 8.0, 2.0) << "eighth " << b;
  // In the input's order: a subsequence of it.
  size_t j = 0;
  for (size_t i = 0; i < in.size() && j < out.size(); ++i)
    if (in[i] == out[j]) ++j;
  EXPECT_EQ(j, out.size());
  // Fewer points than the cap: all of them, appended.
  thin_by_height(std::vector<cv::Point3f>(in.begin(), in.begin() + 10), 300, out);
  EXPECT_EQ(out.size(), 310u);
}

TEST(StreamModel, AtThePointsCapTheFitKeepsItsAccuracy) {
  // The default model (two earlier updates join) on updates of 1,200 points each: 450 of the
  // 3,600 are fitted. The landing and the exit speed hold the tolerances of the fit of 400
  // unthinned points; v_h from the curvature, within 7 % (its spread over seeds at 450 points
  // is 2.6 %; 0.8 % with all 3,600).
  StreamModel::Params p;
  p.exit_motion_window_s = 0;  // a still spout: the exits of three updates are not a motion
  for (unsigned seed = 1; seed <= 5; ++seed) {
    StreamModel m(p);
    m.set_landing_plane({{0, 0, 0.09}, {0, 0, 1}});
    StreamFit f;
    Stream s;
    s.n = 1200;
    for (int k = 0; k < 3; ++k) {
      s.seed = seed * 10 + static_cast<unsigned>(k);
      m.update(s.points(), 1000 + k * 16'000'000, f);
    }
    ASSERT_EQ(f.status, StreamFitStatus::kBallistic) << seed;
    EXPECT_EQ(f.n_points, m.params().max_fit_points) << seed;
    const double vh = std::hypot(s.v0[0], s.v0[1]);
    EXPECT_NEAR(f.horizontal_speed_mps, vh, 0.07 * vh) << seed;
    EXPECT_NEAR(f.exit_speed_mps, cv::norm(s.v0), 0.1 * cv::norm(s.v0)) << seed;
    ASSERT_TRUE(f.landing_valid) << seed;
    EXPECT_LT(hdist(f.landing_point, s.landing(0.09)), 0.003) << seed;
  }
}

TEST(StreamModel, LandingInsideOrOutsideAFittedOpening) {
  OpeningShape shape = OpeningShape::circle(0.05);
  OpeningFit fit;
  fit.fitted = true;
  fit.centre_m = {0.0, 0.0, 0.09};
  fit.T_world_container = cv::Matx44d(1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0.09, 0, 0, 0, 1);
  for (double offset : {0.0, 0.08}) {
    Stream s;
    const cv::Vec3d L0 = s.landing(0.09);
    s.S -= cv::Vec3d(L0[0] - offset, L0[1], 0);  // lands at (offset, 0) on the rim plane
    StreamModel::Params p;
    p.history_updates = 0;
    StreamModel m(p);
    m.set_landing_plane(opening_plane(fit));
    StreamFit f;
    m.update(s.points(), 1000, f);
    ASSERT_TRUE(f.landing_valid);
    EXPECT_LT(hdist(f.landing_point, {offset, 0, 0}), 0.003);
    EXPECT_EQ(relate_to_opening(shape, fit, f.landing_point).inside, offset < 0.05) << offset;
  }
}

}  // namespace
}  // namespace stereoflow
