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
      f.position_m.at<cv::Vec3f>(v, u) =
          cv::Vec3f((u - 160.0) / 480.0 * z, (v - 120.0) / 480.0 * z, z);
      // Per-pixel noise of the relative velocity: ~0.1 m/s across, ~0.5 m/s in depth.
      cv::Vec3f n(rng.gaussian(0.1), rng.gaussian(0.1), rng.gaussian(0.5));
      rel.velocity_mps.at<cv::Vec3f>(v, u) =
          n + (person ? cv::Vec3f(speed, 0, 0) : cv::Vec3f(0, 0, 0));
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

// Objects `params` finds in the still scene with `region` moving at `v`.
size_t objects_with_moving_region(const MovingObjects::Params& params, cv::Rect region,
                                  cv::Vec3f v) {
  DepthFlowField f;
  RelativeFlow rel;
  make_scene(0.0, f, rel);
  rel.velocity_mps(region).setTo(cv::Scalar(v[0], v[1], v[2]));
  MovingObjects mo(kGeom, params);
  std::vector<MovingObject> objects;
  mo.process(f, rel, objects);
  return objects.size();
}

TEST(MovingObjects, SizeFilterDropsSmallBlobs) {
  // A 16x16 px patch moving fast: 4 cells, below min_cells.
  const cv::Rect patch(40, 100, 16, 16);
  EXPECT_EQ(objects_with_moving_region(MovingObjects::Params{}, patch, {2.f, 0.f, 0.f}), 0u);
  MovingObjects::Params p;
  p.min_cells = 2;
  p.min_points = 50;
  p.min_extent_m = 0.05f;
  EXPECT_EQ(objects_with_moving_region(p, patch, {2.f, 0.f, 0.f}), 1u);
}

// A moving region wider than a person (a band across the whole view below the block: 3.3 m
// at 5 m) is no walker.
TEST(MovingObjects, DropsBlobsLargerThanAPerson) {
  const cv::Rect band(0, 208, 320, 32);
  MovingObjects::Params p;
  EXPECT_EQ(objects_with_moving_region(p, band, {1.f, 0.f, 0.f}), 0u);
  p.max_extent_m = 4.f;
  EXPECT_EQ(objects_with_moving_region(p, band, {1.f, 0.f, 0.f}), 1u);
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
      f.position_m.at<cv::Vec3f>(v, u) =
          cv::Vec3f((u - 160.0) / 480.0 * z, (v - 120.0) / 480.0 * z, z);
      rel.velocity_mps.at<cv::Vec3f>(v, u) = {1.f, 0.f, 0.f};
    }
  MovingObjects mo(kGeom, MovingObjects::Params{});
  std::vector<MovingObject> objects;
  mo.process(f, rel, objects);
  EXPECT_EQ(objects.size(), 2u);
}

// The low-texture gate: the same moving block is found over a textured image and not over a
// flat one (camera noise only), where matched motion is no evidence.
TEST(MovingObjects, LowTextureGateNeedsImageTexture) {
  DepthFlowField f;
  RelativeFlow rel;
  make_scene(1.2, f, rel);
  cv::Mat textured(240, 320, CV_8U), flat(240, 320, CV_8U);
  cv::RNG rng(7);
  rng.fill(textured, cv::RNG::UNIFORM, 0, 256);
  rng.fill(flat, cv::RNG::NORMAL, 128, 1.0);  // noise of sigma 1 < image_noise_sigma
  MovingObjects mo(kGeom, MovingObjects::Params{});
  std::vector<MovingObject> objects;
  mo.process(f, rel, objects, textured);
  EXPECT_EQ(objects.size(), 1u);
  mo.process(f, rel, objects, flat);
  EXPECT_TRUE(objects.empty());
  int gated = 0;
  for (const FlowCell& c : mo.cells()) gated += c.texture_snr > 0.f;
  EXPECT_GT(gated, 0);  // the candidates were measured and refused
  MovingObjects::Params off;
  off.min_texture_snr = 0.f;
  MovingObjects ungated(kGeom, off);
  ungated.process(f, rel, objects, flat);
  EXPECT_EQ(objects.size(), 1u);
}

// The consistency gate: the same moving block is an object when its pixels pass the
// left-right and forward-backward checks with margin, and none when they pass them only
// barely (mean margin below min_check_margin), unless the gate is off.
TEST(MovingObjects, ConsistencyGateNeedsCheckMargins) {
  DepthFlowField f;
  RelativeFlow rel;
  make_scene(1.2, f, rel);
  MovingObjects mo(kGeom, MovingObjects::Params{});
  std::vector<MovingObject> objects;
  f.margin.create(f.valid.size(), CV_8UC1);
  f.margin.setTo(230);
  mo.process(f, rel, objects);
  ASSERT_EQ(objects.size(), 1u);
  f.margin.setTo(0.6 * 255);  // below the default 0.7
  mo.process(f, rel, objects);
  EXPECT_TRUE(objects.empty());
  int gated = 0;
  for (const FlowCell& c : mo.cells()) gated += c.check_margin > 0.f && !c.moving;
  EXPECT_GT(gated, 0);  // the candidates were measured and refused
  MovingObjects::Params off;
  off.min_check_margin = 0.f;
  MovingObjects ungated(kGeom, off);
  ungated.process(f, rel, objects);
  EXPECT_EQ(objects.size(), 1u);
}

// Growth past the gates: a walker whose lower half fails the consistency gate (its margins
// near the checks' limits) is one object of its full height, with the velocity of its upper
// half; without growth only the upper half is found. A static region beside it that fails the
// gate too does not join (it does not move with the walker), and nothing grows into an object
// of its own.
// The walker scene whose pixels pass the consistency checks with margin except in `gated`.
void make_gated_scene(const cv::Rect& gated, DepthFlowField& f, RelativeFlow& rel) {
  make_scene(1.2, f, rel);
  f.margin.create(f.valid.size(), CV_8UC1);
  f.margin.setTo(230);
  f.margin(gated).setTo(0.5 * 255);
}

TEST(MovingObjects, AGroupGrowsIntoGatedOutCellsThatMoveWithIt) {
  DepthFlowField f;
  RelativeFlow rel;
  make_gated_scene(cv::Rect(0, 120, 320, 120), f, rel);  // the lower half fails the gate
  MovingObjects::Params p;
  std::vector<MovingObject> objects;
  MovingObjects grown(kGeom, p);
  grown.process(f, rel, objects);
  ASSERT_EQ(objects.size(), 1u);
  EXPECT_NEAR(objects[0].velocity_mps[0], 1.2f, 0.1f);
  EXPECT_NEAR(objects[0].max_m[1] - objects[0].min_m[1], 160.0 / 480.0 * 3.0, 0.1);
  EXPECT_GT(objects[0].bbox_px.height, 140);
  EXPECT_GT(objects[0].bbox_px.height, objects[0].bbox_px.width);
  int n_grown = 0;
  for (const FlowCell& c : grown.cells()) n_grown += c.grown;
  EXPECT_GT(n_grown, 0);

  p.grow_velocity_ratio = 0.f;
  MovingObjects strict(kGeom, p);
  strict.process(f, rel, objects);
  ASSERT_EQ(objects.size(), 1u);
  EXPECT_LT(objects[0].bbox_px.height, 90);  // the upper half only: 40..120 px

  // Only gated-out cells move (the whole walker fails the gate): no object, grown or not.
  f.margin.setTo(0.5 * 255);
  grown.process(f, rel, objects);
  EXPECT_TRUE(objects.empty());
}

// A gated-out candidate that moves unlike the group (here against it) is not taken in.
TEST(MovingObjects, GrowthNeedsTheGroupsVelocity) {
  DepthFlowField f;
  RelativeFlow rel;
  const cv::Rect lower(120, 120, 50, 80);
  make_gated_scene(lower, f, rel);
  rel.velocity_mps(lower) -= cv::Scalar(2.4, 0, 0);  // the lower half moves left at 1.2 m/s
  MovingObjects mo(kGeom, MovingObjects::Params{});
  std::vector<MovingObject> objects;
  mo.process(f, rel, objects);
  ASSERT_EQ(objects.size(), 1u);
  EXPECT_LE(objects[0].bbox_px.y + objects[0].bbox_px.height, 128);
  EXPECT_NEAR(objects[0].velocity_mps[0], 1.2f, 0.1f);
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
