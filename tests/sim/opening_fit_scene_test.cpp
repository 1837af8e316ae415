// Opening fit on the synthetic pouring scene (issue 5 §2 accuracy): the receiver's rim found
// from 2 cm and 5° away within 2 mm and 1°, and failure reported when it cannot be found.
#include <cmath>
#include <memory>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

#include "daemon/core/opening_fit.hpp"
#include "daemon/core/rectification.hpp"
#include "daemon/sim/pouring_scene.hpp"

namespace stereoflow {
namespace {

class OpeningFitSceneTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    scene_ = std::make_unique<PouringScene>(pouring_scenario("water_path"), 7);
    rect_ = std::make_unique<Rectifier>(scene_->calibration());
    cv::Mat raw;
    // Frame 0 of this scenario shows the container above the cup, not pouring yet.
    scene_->render(Side::kLeft, 0, raw, false);
    rect_->rectify(Side::kLeft, raw, left_);
    scene_->render(Side::kRight, 0, raw, false);
    rect_->rectify(Side::kRight, raw, right_);
  }
  static void TearDownTestSuite() {
    scene_.reset();
    rect_.reset();
  }
  static cv::Vec3d rim_centre() {
    const PouringLayout& L = scene_->layout();
    return L.receiver_centre_m + cv::Vec3d(0, 0, L.rim_height_m);
  }
  static cv::Matx44d truth() {
    const cv::Vec3d c = rim_centre();
    return {1, 0, 0, c[0], 0, 1, 0, c[1], 0, 0, 1, c[2], 0, 0, 0, 1};
  }
  static cv::Matx44d start(double shift_m, double tilt_deg, double azimuth) {
    cv::Matx33d dR;
    cv::Rodrigues(cv::Vec3d(std::cos(azimuth + 1), std::sin(azimuth + 1), 0) * (tilt_deg * CV_PI / 180), dR);
    const cv::Vec3d d = cv::normalize(cv::Vec3d(std::cos(azimuth), std::sin(azimuth), 0.4)) * shift_m;
    cv::Matx44d T = truth();
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) T(r, c) = dR(r, c);
      T(r, 3) += d[r];
    }
    return T;
  }
  static std::unique_ptr<PouringScene> scene_;
  static std::unique_ptr<Rectifier> rect_;
  static cv::Mat left_, right_;
};
std::unique_ptr<PouringScene> OpeningFitSceneTest::scene_;
std::unique_ptr<Rectifier> OpeningFitSceneTest::rect_;
cv::Mat OpeningFitSceneTest::left_, OpeningFitSceneTest::right_;

TEST_F(OpeningFitSceneTest, FindsReceiverRimWithinTwoMillimetresAndOneDegree) {
  OpeningFitter fitter(*rect_, scene_->calibration().T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene_->layout().receiver_radius_m);
  for (double azimuth : {0.0, 2.0, 4.0}) {
    const OpeningFit fit = fitter.fit(shape, start(0.02, 5.0, azimuth));
    EXPECT_TRUE(fit.fitted) << fit.reason;
    EXPECT_LT(cv::norm(fit.centre_m - rim_centre()), 0.002) << "azimuth " << azimuth;
    const double axis_deg = std::acos(std::clamp(fit.axis[2], -1.0, 1.0)) * 180 / CV_PI;
    EXPECT_LT(axis_deg, 1.0) << "azimuth " << azimuth << ": centre error " << cv::norm(fit.centre_m - rim_centre())
                             << " m, wall " << fit.wall_m << " m, scale " << fit.scale;
  }
}

TEST_F(OpeningFitSceneTest, FlowRelativeToTheFittedOpening) {
  OpeningFitter fitter(*rect_, scene_->calibration().T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene_->layout().receiver_radius_m);
  const OpeningFit fit = fitter.fit(shape, start(0.02, 5.0, 1.0));
  ASSERT_TRUE(fit.fitted) << fit.reason;
  // A flow average 1 cm beside the rim's centre, 5 cm above it: inside, offset as given.
  const OpeningRelative r = relate_to_opening(shape, fit, rim_centre() + cv::Vec3d(0.01, 0, 0.05));
  EXPECT_TRUE(r.inside);
  EXPECT_NEAR(r.offset_m[0], 0.01, 0.002);
  EXPECT_NEAR(r.height_m, 0.05, 0.003);
  EXPECT_FALSE(relate_to_opening(shape, fit, rim_centre() + cv::Vec3d(0.08, 0, 0.05)).inside);
}

TEST_F(OpeningFitSceneTest, ReportsFailureFarOutsideTheBounds) {
  OpeningFitter fitter(*rect_, scene_->calibration().T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene_->layout().receiver_radius_m);
  cv::Matx44d T = truth();
  T(1, 3) += 0.3;  // 30 cm to the side: three times the translation bound
  const OpeningFit fit = fitter.fit(shape, T);
  EXPECT_FALSE(fit.fitted) << "centre " << fit.centre_m << " quality " << fit.quality;
  EXPECT_FALSE(fit.reason.empty());
}

}  // namespace
}  // namespace stereoflow
