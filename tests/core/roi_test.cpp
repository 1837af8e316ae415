// 3D ROI: inside tests of cones, boxes and exclusions, per-volume apply, the point filter and
// validation messages.
#include "daemon/core/roi.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

namespace stereoflow {
namespace {

// The paper's 3D cone: apex at the spout, opening downwards, 30 degrees, 30 cm long.
RoiCone down_cone() {
  RoiCone c;
  c.apex = {0.01, -0.02, 0.17};
  c.axis = {0, 0, -1};
  c.half_angle_deg = 30;
  c.length_m = 0.30;
  return c;
}

TEST(Roi, ConeContainsItsAxisAndRespectsAngleAndLength) {
  Roi roi;
  roi.cones.push_back(down_cone());
  const cv::Vec3d a = roi.cones[0].apex;
  const double t30 = std::tan(30 * CV_PI / 180);
  EXPECT_TRUE(roi_contains(roi, a));                            // apex (boundary)
  EXPECT_TRUE(roi_contains(roi, a + cv::Vec3d(0, 0, -0.15)));   // on the axis
  EXPECT_TRUE(roi_contains(roi, a + cv::Vec3d(0, 0, -0.30)));   // base centre
  EXPECT_FALSE(roi_contains(roi, a + cv::Vec3d(0, 0, -0.31)));  // past the base
  EXPECT_FALSE(roi_contains(roi, a + cv::Vec3d(0, 0, +0.01)));  // behind the apex
  const double r = 0.1 * t30;                                   // radius at depth 0.1
  EXPECT_TRUE(roi_contains(roi, a + cv::Vec3d(0.99 * r, 0, -0.1)));
  EXPECT_FALSE(roi_contains(roi, a + cv::Vec3d(1.01 * r, 0, -0.1)));
  EXPECT_TRUE(roi_contains(roi, a + cv::Vec3d(0, -0.99 * r, -0.1)));
  EXPECT_FALSE(roi_contains(roi, a + cv::Vec3d(0.75 * r, 0.75 * r, -0.1)));  // |.| = 1.06 r
}

TEST(Roi, ConeAxisIsNormalised) {
  Roi roi;
  roi.cones.push_back(down_cone());
  roi.cones[0].axis = {0, 0, -5};  // same direction, not unit
  const cv::Vec3d a = roi.cones[0].apex;
  EXPECT_TRUE(roi_contains(roi, a + cv::Vec3d(0, 0, -0.29)));
  EXPECT_FALSE(roi_contains(roi, a + cv::Vec3d(0, 0, -0.31)));
}

TEST(Roi, UnionOfVolumesMinusExclusions) {
  Roi roi;
  EXPECT_TRUE(roi_contains(roi, {5, 5, 5}));  // nothing set: everything
  roi.exclusions.push_back({{0.2, -0.05, 0.0}, {0.4, 0.05, 0.3}});
  EXPECT_TRUE(roi_contains(roi, {5, 5, 5}));  // only exclusions: everything but them
  EXPECT_FALSE(roi_contains(roi, {0.3, 0, 0.1}));
  roi.cones.push_back(down_cone());
  roi.boxes.push_back({{-0.15, -0.15, -0.02}, {0.15, 0.15, 0.02}});
  EXPECT_FALSE(roi_contains(roi, {5, 5, 5}));
  EXPECT_TRUE(roi_contains(roi, {0.12, 0.12, 0.0}));    // box only
  EXPECT_TRUE(roi_contains(roi, {0.01, -0.02, 0.10}));  // cone only
  EXPECT_TRUE(roi_contains(roi, {0.01, -0.02, 0.0}));   // both
  roi.exclusions.push_back({{0.0, -0.03, -0.01}, {0.02, -0.01, 0.01}});
  EXPECT_FALSE(roi_contains(roi, {0.01, -0.02, 0.0}));  // excluded from both
  EXPECT_TRUE(roi_contains(roi, {0.01, -0.02, 0.05}));
}

// Paper §VI: an upright image-plane cone and a point cone along the pouring direction.
TEST(Roi, PerVolumeApplySelectsTheStage) {
  Roi roi;
  RoiCone image_cone = down_cone();
  image_cone.axis = {0, 0, 1};
  image_cone.apply = RoiApply::kImage;
  RoiCone point_cone = down_cone();
  point_cone.apply = RoiApply::kPoints;
  roi.cones = {image_cone, point_cone};
  const cv::Vec3d above = point_cone.apex + cv::Vec3d(0, 0, 0.1);
  const cv::Vec3d below = point_cone.apex + cv::Vec3d(0, 0, -0.1);
  EXPECT_FALSE(roi_contains(roi, above));  // default stage: the 3D points
  EXPECT_TRUE(roi_contains(roi, below));
  EXPECT_TRUE(roi_contains(roi, above, RoiApply::kImage));
  EXPECT_FALSE(roi_contains(roi, below, RoiApply::kImage));
  EXPECT_TRUE(roi_contains(roi, above, RoiApply::kBoth));
  EXPECT_TRUE(roi_contains(roi, below, RoiApply::kBoth));
  // An image-only exclusion does not remove points.
  roi.exclusions.push_back(
      {below - cv::Vec3d(0.01, 0.01, 0.01), below + cv::Vec3d(0.01, 0.01, 0.01), RoiApply::kImage});
  EXPECT_TRUE(roi_contains(roi, below));
  EXPECT_FALSE(roi_contains(roi, below, RoiApply::kImage));
}

TEST(Roi, FilterKeepsTheInsidePointsInOrder) {
  Roi roi;
  roi.cones.push_back(down_cone());
  roi.exclusions.push_back({{0.0, -0.03, -0.01}, {0.02, -0.01, 0.01}});
  std::vector<cv::Point3f> pts = {{0.01f, -0.02f, 0.10f},   // in
                                  {0.5f, 0.5f, 0.5f},       // out
                                  {0.01f, -0.02f, 0.0f},    // excluded
                                  {0.02f, -0.02f, -0.05f},  // in
                                  {0.01f, -0.02f, 0.5f}};   // above the apex
  const cv::Point3f* data = pts.data();
  roi_filter_points(roi, pts);
  ASSERT_EQ(pts.size(), 2u);
  EXPECT_FLOAT_EQ(pts[0].z, 0.10f);
  EXPECT_FLOAT_EQ(pts[1].z, -0.05f);
  EXPECT_EQ(pts.data(), data);  // in place
  // An image-only ROI leaves the points alone.
  std::vector<cv::Point3f> all = {{5, 5, 5}, {0, 0, 0}};
  Roi image_only;
  image_only.cones.push_back(down_cone());
  image_only.cones[0].apply = RoiApply::kImage;
  roi_filter_points(image_only, all);
  EXPECT_EQ(all.size(), 2u);
  roi_filter_points(Roi{}, all);
  EXPECT_EQ(all.size(), 2u);
}

// More cones than the filter prepares at once still give the same answer as roi_contains.
TEST(Roi, FilterWithManyConesAgreesWithContains) {
  Roi roi;
  for (int i = 0; i < 40; ++i) {
    RoiCone c = down_cone();
    c.apex = {0.05 * i, 0, 0.2};
    c.half_angle_deg = 5;
    roi.cones.push_back(c);
  }
  std::vector<cv::Point3f> pts;
  for (int i = 0; i < 400; ++i) pts.emplace_back(0.005f * i, 0.003f * (i % 7), 0.1f);
  size_t expected = 0;
  for (const cv::Point3f& p : pts) expected += roi_contains(roi, cv::Vec3d(p.x, p.y, p.z)) ? 1 : 0;
  ASSERT_GT(expected, 0u);
  ASSERT_LT(expected, pts.size());
  roi_filter_points(roi, pts);
  EXPECT_EQ(pts.size(), expected);
}

TEST(Roi, SpoutConeIsTheOnlyConeActingEverywhere) {
  Roi roi;
  RoiCone spout;
  EXPECT_FALSE(roi_spout_cone(roi, spout));
  // The paper's pair (an image cone and a points cone) names no spout.
  RoiCone image = down_cone(), points = down_cone();
  image.apply = RoiApply::kImage;
  points.apply = RoiApply::kPoints;
  roi.cones = {image, points};
  EXPECT_FALSE(roi_spout_cone(roi, spout));
  // A cone from the spout along the stream, in the container's frame, moved with it.
  RoiCone chord = down_cone();
  chord.frame = RoiFrame::kContainer;
  roi.cones.push_back(chord);
  roi.T_world_container = cv::Matx44d(1, 0, 0, 0.1, 0, 1, 0, 0.2, 0, 0, 1, 0.3, 0, 0, 0, 1);
  ASSERT_TRUE(roi_spout_cone(roi, spout));
  EXPECT_LT(cv::norm(spout.apex - (chord.apex + cv::Vec3d(0.1, 0.2, 0.3))), 1e-12);
  EXPECT_LT(cv::norm(spout.axis - chord.axis), 1e-12);
  // Two of them: ambiguous.
  roi.cones.push_back(down_cone());
  EXPECT_FALSE(roi_spout_cone(roi, spout));
}

TEST(Roi, ValidateNamesTheBadField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  Roi roi;
  roi.cones = {down_cone(), down_cone()};
  roi.boxes.push_back({{0, 0, 0}, {1, 1, 1}});
  roi.exclusions.push_back({{0, 0, 0}, {1, 1, 1}});
  EXPECT_EQ(roi_validate(roi), "");
  EXPECT_EQ(roi_validate(Roi{}), "");
  auto with = [&](auto change) {
    Roi r = roi;
    change(r);
    return roi_validate(r);
  };
  EXPECT_EQ(with([](Roi& r) { r.cones[1].half_angle_deg = 90; }),
            "cones[1].half_angle_deg: must be in (0, 90)");
  EXPECT_EQ(with([](Roi& r) { r.cones[0].half_angle_deg = 0; }),
            "cones[0].half_angle_deg: must be in (0, 90)");
  EXPECT_EQ(with([](Roi& r) {
              r.cones[1].axis = {0, 0, 0};
            }),
            "cones[1].axis: must be a finite non-zero vector");
  EXPECT_EQ(with([&](Roi& r) {
              r.cones[0].axis = {nan, 0, 1};
            }),
            "cones[0].axis: must be a finite non-zero vector");
  EXPECT_EQ(with([&](Roi& r) {
              r.cones[0].apex = {0, INFINITY, 0};
            }),
            "cones[0].apex: must be finite");
  EXPECT_EQ(with([](Roi& r) { r.cones[0].length_m = 0; }),
            "cones[0].length_m: must be a positive finite number");
  EXPECT_EQ(with([](Roi& r) { r.boxes[0].min = {0, 2, 0}; }), "boxes[0]: min must be <= max (y)");
  EXPECT_EQ(with([&](Roi& r) {
              r.exclusions[0].max = {1, 1, nan};
            }),
            "exclusions[0].max: must be finite");
  EXPECT_EQ(with([](Roi& r) { r.boxes[0].apply = static_cast<RoiApply>(7); }),
            "boxes[0].apply: must be both, image or points");
}

}  // namespace
}  // namespace stereoflow
