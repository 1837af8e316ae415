#include "daemon/core/moving_objects.hpp"

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

const DisparityGeometry kGeom = DisparityGeometry::pinhole(480.0, 160.0, 120.0, 0.12);

// A wall at 5 m; a "person" block at 3 m moving at `speed` m/s to the right.
void make_scene(double speed, DepthFlowField& f, RelativeFlow& rel) {
  const cv::Size size(320, 240);
  f.position_m.create(size, CV_32FC3);
  f.prev_position_m.create(size, CV_32FC3);
  f.valid.create(size, CV_8UC1);
  f.valid.setTo(255);
  f.dt_s = 1.0 / 30.0;
  rel.velocity_mps.create(size, CV_32FC3);
  rel.has_motion = true;
  cv::RNG rng(3);
  for (int v = 0; v < size.height; ++v)
    for (int u = 0; u < size.width; ++u) {
      const bool person = u >= 120 && u < 170 && v >= 40 && v < 200;
      const double z = person ? 3.0 : 5.0;
      f.position_m.at<cv::Vec3f>(v, u) = cv::Vec3f((u - 160.0) / 480.0 * z, (v - 120.0) / 480.0 * z, z);
      // Per-pixel noise of the relative velocity: ~0.1 m/s across, ~0.5 m/s in depth.
      cv::Vec3f n(rng.gaussian(0.1), rng.gaussian(0.1), rng.gaussian(0.5));
      rel.velocity_mps.at<cv::Vec3f>(v, u) = n + (person ? cv::Vec3f(speed, 0, 0) : cv::Vec3f(0, 0, 0));
    }
  rel.valid = f.valid;
}

TEST(MovingObjects, FindsTheWalkerAndNothingElse) {
  DepthFlowField f;
  RelativeFlow rel;
  make_scene(1.2, f, rel);
  MovingObjects::Params p;
  MovingObjects mo(kGeom, p);
  std::vector<MovingObject> objects;
  mo.process(f, rel, objects);
  ASSERT_EQ(objects.size(), 1u);
  const MovingObject& o = objects[0];
  EXPECT_NEAR(o.velocity_mps[0], 1.2f, 0.1f);
  EXPECT_NEAR(o.centroid_m[2], 3.0f, 0.05f);
  EXPECT_NEAR(o.max_m[1] - o.min_m[1], 160.0 / 480.0 * 3.0, 0.1);
  EXPECT_GT(o.bbox_px.area(), 40 * 140);
  EXPECT_LT(o.bbox_px.area(), 70 * 180);
  EXPECT_GT(o.confidence, 0.f);

  make_scene(0.0, f, rel);
  mo.process(f, rel, objects);
  EXPECT_TRUE(objects.empty());
  // No ego-motion known: nothing can be called moving.
  make_scene(1.2, f, rel);
  rel.has_motion = false;
  mo.process(f, rel, objects);
  EXPECT_TRUE(objects.empty());
}

TEST(MovingObjects, SizeFilterDropsSmallBlobs) {
  DepthFlowField f;
  RelativeFlow rel;
  make_scene(0.0, f, rel);
  // A 16x16 px patch moving fast: 4 cells, below min_cells.
  for (int v = 100; v < 116; ++v)
    for (int u = 40; u < 56; ++u) rel.velocity_mps.at<cv::Vec3f>(v, u) = {2.f, 0.f, 0.f};
  MovingObjects mo(kGeom, MovingObjects::Params{});
  std::vector<MovingObject> objects;
  mo.process(f, rel, objects);
  EXPECT_TRUE(objects.empty());
  MovingObjects::Params p;
  p.min_cells = 2;
  p.min_points = 50;
  p.min_extent_m = 0.05f;
  MovingObjects loose(kGeom, p);
  loose.process(f, rel, objects);
  EXPECT_EQ(objects.size(), 1u);
}

TEST(MovingObjects, DepthGapSeparatesTouchingObjects) {
  DepthFlowField f;
  RelativeFlow rel;
  make_scene(0.0, f, rel);
  // Two adjacent moving blocks at 2 m and 4 m (on cell boundaries: a cell half on a moving
  // block and half on the still wall takes the median and is a blob of its own).
  for (int v = 40; v < 200; ++v)
    for (int u = 64; u < 160; ++u) {
      const double z = u < 110 ? 2.0 : 4.0;
      f.position_m.at<cv::Vec3f>(v, u) = cv::Vec3f((u - 160.0) / 480.0 * z, (v - 120.0) / 480.0 * z, z);
      rel.velocity_mps.at<cv::Vec3f>(v, u) = {1.f, 0.f, 0.f};
    }
  MovingObjects mo(kGeom, MovingObjects::Params{});
  std::vector<MovingObject> objects;
  mo.process(f, rel, objects);
  EXPECT_EQ(objects.size(), 2u);
}

TEST(MovingObjects, FlowOnlyModeFindsMovingRegion) {
  cv::Mat flow(240, 320, CV_32FC2, cv::Scalar(0.05f, 0.f));
  flow(cv::Rect(200, 50, 40, 120)).setTo(cv::Scalar(2.5f, 0.3f));
  MovingObjects mo(kGeom, MovingObjects::Params{});
  std::vector<ImageRegion> regions;
  mo.process_flow_only(flow, cv::Mat(), regions);
  ASSERT_EQ(regions.size(), 1u);
  // Cells are moving when their median is: the last row of cells is only 2/8 covered.
  EXPECT_EQ(regions[0].bbox_px, cv::Rect(200, 48, 40, 120));
  EXPECT_NEAR(regions[0].mean_flow_px, std::hypot(2.5f, 0.3f), 1e-3f);
}

}  // namespace
}  // namespace stereoflow
