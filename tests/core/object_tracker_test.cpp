#include "daemon/core/object_tracker.hpp"

#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>

namespace stereoflow {
namespace {

const DisparityGeometry kGeom = DisparityGeometry::pinhole(480.0, 320.0, 240.0, 0.12);

MovingObject detection(cv::Vec3f c, cv::Vec3f v) {
  MovingObject d;
  d.centroid_m = c;
  d.velocity_mps = v;
  d.points = 1000;
  d.cells = 20;
  return d;
}

TEST(ObjectTracker, ConfirmsTracksAndFiltersVelocity) {
  ObjectTracker tracker(kGeom, ObjectTracker::Params{});
  std::vector<TrackedObject> out;
  cv::RNG rng(1);
  const double dt = 1.0 / 30.0;
  const cv::Vec3f v(1.0f, 0.f, -0.5f);
  int id = -1;
  for (int i = 0; i < 60; ++i) {
    const cv::Vec3f c = cv::Vec3f(-1.f, 0.2f, 5.f) + v * static_cast<float>(i * dt);
    // Depth-direction noise is large, as stereo gives it.
    const cv::Vec3f noise_v(rng.gaussian(0.2), rng.gaussian(0.2), rng.gaussian(1.0));
    const cv::Vec3f noise_p(rng.gaussian(0.03), rng.gaussian(0.03), rng.gaussian(0.1));
    tracker.update({detection(c + noise_p, v + noise_v)}, RigidMotion{}, dt, out);
    if (i == 0) {
      EXPECT_TRUE(out.empty());  // one detection: nothing to check its velocity against
      continue;
    }
    ASSERT_EQ(out.size(), 1u) << i;
    // Tentative from the second consistent detection, confirmed from the third.
    EXPECT_EQ(out[0].confirmed, i >= 2) << i;
    if (id < 0) id = out[0].id;
    EXPECT_EQ(out[0].id, id);
  }
  EXPECT_LT(cv::norm(out[0].velocity_mps - v), 0.2);
  EXPECT_GT(out[0].confidence, 0.9f);
}

// Multi-frame confirmation: a blob that stays where it is while its measured velocity flips
// from frame to frame (noise matched on a flat surface) is never reported; the same blob with
// a steady velocity is, after confirm_hits detections.
TEST(ObjectTracker, ConfirmsOnlyConsistentVelocities) {
  const double dt = 1.0 / 30.0;
  std::vector<TrackedObject> out;
  ObjectTracker flicker(kGeom, ObjectTracker::Params{});
  int reported = 0;
  for (int i = 0; i < 30; ++i) {
    const float s = i % 2 ? 1.f : -1.f;
    flicker.update({detection({0.5f, 0.f, 4.f}, {1.5f * s, 0.f, 0.f})}, RigidMotion{}, dt, out);
    reported += !out.empty();
  }
  EXPECT_EQ(reported, 0);
  EXPECT_EQ(flicker.track_count(), 1u);  // associated every frame, just never confirmed

  ObjectTracker steady(kGeom, ObjectTracker::Params{});
  for (int i = 0; i < 3; ++i)
    steady.update({detection({0.5f + 0.05f * static_cast<float>(i), 0.f, 4.f}, {1.5f, 0.f, 0.f})},
                  RigidMotion{}, dt, out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_TRUE(out[0].confirmed);

  // With the consistency test off, the flickering blob is confirmed like any other.
  ObjectTracker::Params off;
  off.consistency_sigmas = 0.f;
  ObjectTracker any(kGeom, off);
  for (int i = 0; i < 3; ++i) {
    const float s = i % 2 ? 1.f : -1.f;
    any.update({detection({0.5f, 0.f, 4.f}, {1.5f * s, 0.f, 0.f})}, RigidMotion{}, dt, out);
  }
  EXPECT_EQ(out.size(), 1u);
}

// A tentative track is reported only while it has been detected in every frame since it
// started: a blob that appears, vanishes for a frame and reappears with the same velocity is
// not reported before it is confirmed; with tentative_hits 0 nothing unconfirmed is.
TEST(ObjectTracker, ReportsTentativeTracksOnlyWithoutGaps) {
  const double dt = 1.0 / 30.0;
  const cv::Vec3f v(1.2f, 0.f, 0.f);
  auto at = [&](int i) {
    return detection(cv::Vec3f(0.5f, 0.f, 4.f) + v * static_cast<float>(i * dt), v);
  };
  std::vector<TrackedObject> out;
  ObjectTracker gap(kGeom, ObjectTracker::Params{});
  gap.update({at(0)}, RigidMotion{}, dt, out);
  gap.update({}, RigidMotion{}, dt, out);
  EXPECT_TRUE(out.empty());
  gap.update({at(2)}, RigidMotion{}, dt, out);
  EXPECT_TRUE(out.empty());  // two consistent detections, but with a gap
  gap.update({at(3)}, RigidMotion{}, dt, out);
  ASSERT_EQ(out.size(), 1u);  // the third confirms it
  EXPECT_TRUE(out[0].confirmed);

  ObjectTracker::Params none;
  none.tentative_hits = 0;
  ObjectTracker confirmed_only(kGeom, none);
  confirmed_only.update({at(0)}, RigidMotion{}, dt, out);
  confirmed_only.update({at(1)}, RigidMotion{}, dt, out);
  EXPECT_TRUE(out.empty());
  confirmed_only.update({at(2)}, RigidMotion{}, dt, out);
  EXPECT_EQ(out.size(), 1u);

  ObjectTracker tentative(kGeom, ObjectTracker::Params{});
  tentative.update({at(0)}, RigidMotion{}, dt, out);
  tentative.update({at(1)}, RigidMotion{}, dt, out);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_FALSE(out[0].confirmed);
}

TEST(ObjectTracker, CompensatesEgoMotionAndDropsLostTracks) {
  // A still object seen from a rig that drives forward and turns: in camera coordinates it
  // moves, but the track's world-relative velocity stays ~0 when the ego-motion is applied.
  ObjectTracker tracker(kGeom, ObjectTracker::Params{});
  std::vector<TrackedObject> out;
  const double dt = 1.0 / 30.0;
  RigidMotion ego;
  cv::Rodrigues(cv::Vec3d(0, 0.01, 0), ego.R);
  ego.t = {0.0, 0.0, -0.02};
  cv::Vec3d p(0.5, 0.0, 4.0);
  for (int i = 0; i < 30; ++i) {
    p = ego.apply(p);
    tracker.update({detection(cv::Vec3f(p), {0, 0, 0})}, ego, dt, out);
  }
  ASSERT_EQ(out.size(), 1u);
  EXPECT_LT(cv::norm(out[0].velocity_mps), 0.05);
  EXPECT_LT(cv::norm(cv::Vec3d(out[0].position_m) - p), 0.05);
  // Detections stop: reported while coasting one frame, then hidden, then dropped.
  tracker.update({}, ego, dt, out);
  EXPECT_EQ(out.size(), 1u);
  for (int i = 0; i < 6; ++i) tracker.update({}, ego, dt, out);
  EXPECT_TRUE(out.empty());
  EXPECT_EQ(tracker.track_count(), 0u);
}

TEST(ObjectTracker, KeepsTwoCrossingTracksApart) {
  ObjectTracker tracker(kGeom, ObjectTracker::Params{});
  std::vector<TrackedObject> out;
  const double dt = 1.0 / 30.0;
  for (int i = 0; i < 20; ++i) {
    const float s = static_cast<float>(i * dt);
    tracker.update({detection({-1.f + 1.2f * s, 0.f, 4.f}, {1.2f, 0, 0}),
                    detection({1.f - 1.2f * s, 0.f, 6.f}, {-1.2f, 0, 0})},
                   RigidMotion{}, dt, out);
  }
  ASSERT_EQ(out.size(), 2u);
  EXPECT_NE(out[0].id, out[1].id);
  EXPECT_GT(out[0].velocity_mps[0] * out[1].velocity_mps[0], -2.0f);
  EXPECT_LT(out[0].velocity_mps[0] * out[1].velocity_mps[0], 0.f);
}

}  // namespace
}  // namespace stereoflow
