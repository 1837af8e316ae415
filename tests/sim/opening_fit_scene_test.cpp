// Opening fit on the synthetic pouring scene (its accuracy): the receiver's rim found
// from 2 cm and 5° away within 2 mm and 1°, and failure reported when it cannot be found.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

#include "core/cup_scene.hpp"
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

// Held-out members (seeds 1000+) of the scene family: cups of other radii, walls, colours,
// rooms and rigs. Frame 0 of each, 20 starts 2 cm / 5° off; prints the share within 2 mm and
// 1° and the worst error of a fit reported as fitted. STEREOFLOW_EXTENDED=1 runs it
// (STEREOFLOW_FAMILY_COUNT members, default 10).
TEST(OpeningFitSceneFamily, HeldOutMembers) {
  const char* ext = std::getenv("STEREOFLOW_EXTENDED");
  if (!ext || std::atoi(ext) == 0) GTEST_SKIP() << "set STEREOFLOW_EXTENDED=1";
  const char* cnt = std::getenv("STEREOFLOW_FAMILY_COUNT");
  const int count = cnt ? std::atoi(cnt) : 10;
  int fits = 0, right = 0, fitted = 0;
  double worst_fitted_mm = 0;
  for (int seed = 1000; seed < 1000 + count; ++seed) {
    PouringScene scene(pouring_family_member("water_path", static_cast<uint64_t>(seed)), static_cast<uint64_t>(seed));
    const Rectifier rect(scene.calibration());
    cv::Mat raw, left, right_img;
    scene.render(Side::kLeft, 0, raw, false);
    rect.rectify(Side::kLeft, raw, left);
    scene.render(Side::kRight, 0, raw, false);
    rect.rectify(Side::kRight, raw, right_img);
    const PouringLayout& L = scene.layout();
    const cv::Vec3d c = L.receiver_centre_m + cv::Vec3d(0, 0, L.rim_height_m);
    const cv::Matx44d truth(1, 0, 0, c[0], 0, 1, 0, c[1], 0, 0, 1, c[2], 0, 0, 0, 1);
    OpeningFitter fitter(rect, scene.calibration().T_world_camera);
    fitter.set_images(left, right_img);
    const OpeningShape shape = OpeningShape::circle(L.receiver_radius_m);
    int right_here = 0;
    for (uint32_t k = 0; k < 20; ++k) {
      const OpeningFit fit = fitter.fit(shape, testing::perturbed_start(truth, k));
      const double e_mm = cv::norm(fit.centre_m - c) * 1000;
      const double e_deg = std::acos(std::clamp(fit.axis[2], -1.0, 1.0)) * 180 / CV_PI;
      const bool ok = e_mm < 2.0 && e_deg < 1.0;
      ++fits;
      right += ok;
      right_here += ok;
      if (fit.fitted) ++fitted, worst_fitted_mm = std::max(worst_fitted_mm, e_mm);
      if (!ok || !fit.fitted)
        std::printf("  member %d start %u: %.2f mm %.2f deg fitted %d %s\n", seed, k, e_mm, e_deg, fit.fitted,
                    fit.reason.c_str());
    }
    std::printf("member %d: radius %.1f mm wall %.1f mm: %d/20 right\n", seed, L.receiver_radius_m * 1000,
                L.wall_m * 1000, right_here);
  }
  std::printf("scene family 1000..%d: %d/%d within 2 mm and 1deg (%.1f%%); %d fitted; worst fitted error %.2f mm\n",
              999 + count, right, fits, 100.0 * right / std::max(1, fits), fitted, worst_fitted_mm);
  EXPECT_GE(right, 0.95 * fits);
  EXPECT_LT(worst_fitted_mm, 5.0);
}

}  // namespace
}  // namespace stereoflow
