// Image-plane ROI: projected cones and boxes, exclusions, volumes behind or around the camera.
#include "daemon/core/roi_mask.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include <opencv2/calib3d.hpp>

#include "daemon/core/input_error.hpp"
#include "tests/core/rectified_rig.hpp"

namespace stereoflow {
namespace {

using test::project;
using test::world_is_rectified;
StereoCalibration rig() { return test::rectified_test_rig(); }

uint8_t at(const cv::Mat& m, cv::Point2d p) { return m.at<uint8_t>(cvRound(p.y), cvRound(p.x)); }

class RoiMaskTest : public ::testing::Test {
 protected:
  RoiMaskTest() : rect_(rig()), renderer_(rect_), T_(world_is_rectified(rect_)) {}
  Rectifier rect_;
  RoiMaskRenderer renderer_;
  cv::Matx44d T_;
  cv::Mat left_, right_;
};

// A cone whose axis points at the camera shows its base disc, centred on the apex's image.
TEST_F(RoiMaskTest, ConePointingAtTheCameraIsADisc) {
  for (int cam = 0; cam < 2; ++cam) {
    const cv::Matx34d& P = cam == 0 ? rect_.P1() : rect_.P2();
    const cv::Vec3d centre_cam(cam == 0 ? 0.0 : -P(0, 3) / P(0, 0), 0, 0);
    RoiCone c;
    c.apex = {0.03, -0.02, 0.7};
    c.axis = cv::normalize(centre_cam - c.apex);
    c.half_angle_deg = 12;
    c.length_m = 0.3;
    Roi roi;
    roi.cones.push_back(c);
    renderer_.render(roi, T_, left_, right_);
    ASSERT_EQ(left_.size(), rect_.size());
    ASSERT_EQ(left_.type(), CV_8UC1);
    const cv::Mat& m = cam == 0 ? left_ : right_;
    const double dist_base = cv::norm(c.apex - centre_cam) - c.length_m;
    const double r_px =
        rect_.focal_px() * c.length_m * std::tan(c.half_angle_deg * CV_PI / 180) / dist_base;
    const cv::Point2d centre = project(P, c.apex);
    EXPECT_EQ(at(m, centre), 255) << cam;
    for (int k = 0; k < 12; ++k) {
      const cv::Point2d dir(std::cos(k * CV_PI / 6), std::sin(k * CV_PI / 6));
      EXPECT_EQ(at(m, centre + 0.93 * r_px * dir), 255) << cam << " " << k;
      EXPECT_EQ(at(m, centre + 1.07 * r_px * dir), 0) << cam << " " << k;
    }
    const double area = cv::countNonZero(m);
    EXPECT_NEAR(area / (CV_PI * r_px * r_px), 1.0, 0.04) << cam;
    // Seen from the other camera it is no disc, and it sits elsewhere by the disparity.
    const cv::Mat& other = cam == 0 ? right_ : left_;
    EXPECT_EQ(at(other, centre), 0) << cam;
  }
}

// Ray-marched silhouette of a generic cone: every pixel whose ray meets the cone is inside the
// mask (the mask is conservative), and the mask adds little beyond it.
TEST_F(RoiMaskTest, MaskCoversTheConeSilhouette) {
  RoiCone c;
  c.apex = {-0.05, -0.12, 0.45};
  c.axis = cv::normalize(cv::Vec3d(0.2, 1.0, 0.3));
  c.half_angle_deg = 25;
  c.length_m = 0.25;
  Roi roi;
  roi.cones.push_back(c);
  renderer_.render(roi, T_, left_, right_);
  for (int cam = 0; cam < 2; ++cam) {
    const cv::Mat& m = cam == 0 ? left_ : right_;
    const cv::Matx34d& P = cam == 0 ? rect_.P1() : rect_.P2();
    const cv::Vec3d centre(cam == 0 ? 0.0 : -P(0, 3) / P(0, 0), 0, 0);
    int hits = 0, missed = 0, extra = 0, inside = 0;
    for (int v = 2; v < 480; v += 6)
      for (int u = 2; u < 640; u += 6) {
        const cv::Vec3d dir((u - P(0, 2)) / P(0, 0), (v - P(1, 2)) / P(1, 1), 1.0);
        bool hit = false;
        for (double z = 0.05; z < 1.2 && !hit; z += 0.001)
          hit = roi_contains(roi, centre + dir * z);
        const bool in = m.at<uint8_t>(v, u) != 0;
        hits += hit;
        inside += in;
        missed += hit && !in;
        extra += in && !hit;
      }
    EXPECT_GT(hits, 200) << cam;
    EXPECT_EQ(missed, 0) << cam;
    EXPECT_LT(extra, 0.05 * inside) << cam;
  }
}

TEST_F(RoiMaskTest, ExclusionsAreRemoved) {
  RoiCone c;
  c.apex = {0, -0.15, 0.5};
  c.axis = {0, 1, 0};
  c.half_angle_deg = 30;
  c.length_m = 0.3;
  RoiBox ex{{-0.2, -0.05, 0.3}, {0.2, 0.0, 0.7}};
  Roi roi;
  roi.cones.push_back(c);
  renderer_.render(roi, T_, left_, right_);
  const cv::Point2d inside_both = project(rect_.P1(), {0, -0.03, 0.5});
  const cv::Point2d cone_only = project(rect_.P1(), {0, 0.05, 0.5});
  EXPECT_EQ(at(left_, inside_both), 255);
  EXPECT_EQ(at(left_, cone_only), 255);
  roi.exclusions.push_back(ex);
  renderer_.render(roi, T_, left_, right_);
  EXPECT_EQ(at(left_, inside_both), 0);
  EXPECT_EQ(at(left_, cone_only), 255);
  EXPECT_EQ(at(right_, project(rect_.P2(), {0, -0.03, 0.5})), 0);
  EXPECT_EQ(at(right_, project(rect_.P2(), {0, 0.05, 0.5})), 255);
  // Only exclusions: everything else stays.
  Roi only_ex;
  only_ex.exclusions.push_back(ex);
  renderer_.render(only_ex, T_, left_, right_);
  EXPECT_EQ(at(left_, inside_both), 0);
  EXPECT_EQ(left_.at<uint8_t>(470, 10), 255);
}

// A box from behind the camera to 1 m in front, on the +x side: no crash, the right side of
// the image is inside and the left side is not.
TEST_F(RoiMaskTest, VolumePartlyBehindTheCamera) {
  Roi roi;
  roi.boxes.push_back({{0.05, -0.5, -0.5}, {0.5, 0.5, 1.0}});
  renderer_.render(roi, T_, left_, right_);
  const double cx = rect_.P1()(0, 2), f = rect_.focal_px();
  for (int v : {100, 240, 380}) {
    for (int u = 0; u < cvFloor(cx); u += 7) EXPECT_EQ(left_.at<uint8_t>(v, u), 0) << u << "," << v;
    for (int u = cvCeil(cx + f * 0.05 / 1.0) + 2; u < 640; u += 7)
      EXPECT_EQ(left_.at<uint8_t>(v, u), 255) << u << "," << v;
  }
  // The camera inside a cone whose apex is behind it: the whole view is inside.
  Roi around;
  RoiCone c;
  c.apex = {0, 0, -0.2};
  c.axis = {0, 0, 1};
  c.half_angle_deg = 50;
  c.length_m = 2.0;
  around.cones.push_back(c);
  renderer_.render(around, T_, left_, right_);
  EXPECT_EQ(cv::countNonZero(left_), 640 * 480);
  EXPECT_EQ(cv::countNonZero(right_), 640 * 480);
  // Entirely behind: nothing.
  Roi behind;
  behind.boxes.push_back({{-0.1, -0.1, -0.5}, {0.1, 0.1, -0.1}});
  renderer_.render(behind, T_, left_, right_);
  EXPECT_EQ(cv::countNonZero(left_), 0);
}

TEST_F(RoiMaskTest, PointOnlyVolumesAndNoRoiGiveFullMasks) {
  Roi roi;
  renderer_.render(roi, T_, left_, right_);
  EXPECT_EQ(cv::countNonZero(left_), 640 * 480);
  RoiCone c;
  c.apex = {0, -0.1, 0.5};
  c.apply = RoiApply::kPoints;
  roi.cones.push_back(c);
  renderer_.render(roi, T_, left_, right_);
  EXPECT_EQ(cv::countNonZero(left_), 640 * 480);
  EXPECT_EQ(cv::countNonZero(right_), 640 * 480);
  roi.cones[0].apply = RoiApply::kImage;
  renderer_.render(roi, T_, left_, right_);
  EXPECT_LT(cv::countNonZero(left_), 640 * 480);
}

// The camera moves: the mask follows the pose (a world point stays inside as long as the
// volume does), and the buffers are reused.
TEST_F(RoiMaskTest, FollowsThePoseAndReusesBuffers) {
  Roi roi;
  RoiBox b{{-0.03, -0.03, 0.47}, {0.03, 0.03, 0.53}};
  roi.boxes.push_back(b);
  renderer_.render(roi, T_, left_, right_);
  const uint8_t* data = left_.data;
  EXPECT_EQ(at(left_, project(rect_.P1(), {0, 0, 0.5})), 255);
  // Camera moved 0.1 m along +x in the world: the box appears to the left of where it was.
  cv::Matx44d moved = T_;
  moved(0, 3) += 0.1;
  renderer_.render(roi, moved, left_, right_);
  EXPECT_EQ(left_.data, data);
  EXPECT_EQ(at(left_, project(rect_.P1(), {0, 0, 0.5})), 0);
  EXPECT_EQ(at(left_, project(rect_.P1(), {-0.1, 0, 0.5})), 255);
}

TEST_F(RoiMaskTest, SingularPoseIsAnInputError) {
  Roi roi;
  roi.boxes.push_back({{-0.03, -0.03, 0.47}, {0.03, 0.03, 0.53}});
  EXPECT_THROW(renderer_.render(roi, cv::Matx44d::zeros(), left_, right_), InputError);
}

}  // namespace
}  // namespace stereoflow
