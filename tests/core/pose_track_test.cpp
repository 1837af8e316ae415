#include "daemon/core/pose_track.hpp"

#include <cmath>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

cv::Matx44d pose(double yaw_rad, double x) {
  cv::Matx44d T = cv::Matx44d::eye();
  T(0, 0) = std::cos(yaw_rad);
  T(0, 1) = -std::sin(yaw_rad);
  T(1, 0) = std::sin(yaw_rad);
  T(1, 1) = std::cos(yaw_rad);
  T(0, 3) = x;
  return T;
}

TEST(PoseTrack, InitialUntilFirstSample) {
  PoseTrack t(pose(0.1, 2.0));
  EXPECT_NEAR(t.at(123)(0, 3), 2.0, 1e-12);
}

TEST(PoseTrack, InterpolatesTranslationAndRotation) {
  PoseTrack t;
  t.add(0, pose(0.0, 0.0));
  t.add(1000, pose(0.4, 1.0));
  const cv::Matx44d m = t.at(250);
  EXPECT_NEAR(m(0, 3), 0.25, 1e-9);
  EXPECT_NEAR(std::atan2(m(1, 0), m(0, 0)), 0.1, 1e-9);
}

TEST(PoseTrack, HoldsOutsideTheSamples) {
  PoseTrack t;
  t.add(100, pose(0.0, 1.0));
  t.add(200, pose(0.0, 2.0));
  EXPECT_NEAR(t.at(0)(0, 3), 1.0, 1e-12);
  EXPECT_NEAR(t.at(999)(0, 3), 2.0, 1e-12);
}

TEST(PoseTrack, OutOfOrderAndDuplicateSamples) {
  PoseTrack t;
  t.add(0, pose(0, 0));
  t.add(200, pose(0, 2));
  t.add(100, pose(0, 5));  // late sample lands in order
  EXPECT_NEAR(t.at(100)(0, 3), 5.0, 1e-12);
  EXPECT_NEAR(t.at(150)(0, 3), 3.5, 1e-12);
  t.add(100, pose(0, 1));  // same time replaces
  EXPECT_EQ(t.size(), 3u);
  EXPECT_NEAR(t.at(100)(0, 3), 1.0, 1e-12);
}

TEST(PoseTrack, BoundedCapacityKeepsNewest) {
  PoseTrack t;
  for (int i = 0; i < 1000; ++i) t.add(i, pose(0, i));
  EXPECT_EQ(t.size(), PoseTrack::kCapacity);
  EXPECT_NEAR(t.at(999)(0, 3), 999.0, 1e-12);
  EXPECT_NEAR(t.at(0)(0, 3), 1000.0 - PoseTrack::kCapacity, 1e-12);
}

}  // namespace
}  // namespace stereoflow
