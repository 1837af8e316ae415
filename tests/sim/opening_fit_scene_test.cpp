// Opening fit on the synthetic pouring scene (its accuracy): the receiver's rim found
// from 2 cm and 5° away within 2 mm and 1°, and failure reported when it cannot be found.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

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
    cv::Rodrigues(
        cv::Vec3d(std::cos(azimuth + 1), std::sin(azimuth + 1), 0) * (tilt_deg * CV_PI / 180), dR);
    const cv::Vec3d d =
        cv::normalize(cv::Vec3d(std::cos(azimuth), std::sin(azimuth), 0.4)) * shift_m;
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
    EXPECT_LT(axis_deg, 1.0) << "azimuth " << azimuth << ": centre error "
                             << cv::norm(fit.centre_m - rim_centre()) << " m, wall " << fit.wall_m
                             << " m, scale " << fit.scale;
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

int env_int(const char* name, int fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : fallback;
}

// Draws the true rim's two borders (green), and a fit's rim (red: fitted, blue: refused) over
// both images, cropped around the cup and enlarged 3x, into <dir>/scene_fit_<seed>_<start>.png.
void dump_fit(const char* dir, int seed, int k, const OpeningFitter& fitter, const cv::Mat& left,
              const cv::Mat& right, const OpeningShape& shape, const cv::Matx44d& truth,
              double wall_m, const OpeningFit& fit) {
  cv::Mat pair, out;
  cv::hconcat(left, right, pair);
  cv::cvtColor(pair, out, cv::COLOR_GRAY2BGR);
  const int k3 = 6;
  cv::resize(out, out, cv::Size(), k3, k3, cv::INTER_NEAREST);
  std::vector<cv::Point2d> l, r;
  auto draw = [&](const cv::Matx44d& T, double scale, const cv::Scalar& colour) {
    fitter.project(shape, T, l, r, scale);
    for (size_t i = 0; i < l.size(); ++i) {
      const size_t j = (i + 1) % l.size();
      const cv::Point2d dx(left.cols, 0);
      cv::line(out, (l[i] + cv::Point2d(0.5, 0.5)) * k3, (l[j] + cv::Point2d(0.5, 0.5)) * k3,
               colour, 1, cv::LINE_AA);
      cv::line(out, (r[i] + dx + cv::Point2d(0.5, 0.5)) * k3,
               (r[j] + dx + cv::Point2d(0.5, 0.5)) * k3, colour, 1, cv::LINE_AA);
    }
  };
  const double radius = cv::norm(shape.polyline_m[0] - shape.centre());
  draw(truth, 1.0, cv::Scalar(0, 200, 0));
  draw(truth, 1.0 - wall_m / radius, cv::Scalar(0, 200, 0));
  const cv::Scalar colour = fit.fitted ? cv::Scalar(0, 0, 255) : cv::Scalar(255, 0, 0);
  draw(fit.T_world_container, fit.scale, colour);
  if (fit.wall_m > 0) draw(fit.T_world_container, fit.scale - fit.wall_m / radius, colour);
  // Crop: the true rim's box in each image, grown by half its size, side by side.
  fitter.project(shape, truth, l, r, 1.0);
  const cv::Rect bl = cv::boundingRect(std::vector<cv::Point2f>(l.begin(), l.end()));
  const cv::Rect br = cv::boundingRect(std::vector<cv::Point2f>(r.begin(), r.end()));
  auto grow = [&](cv::Rect b, int x0) {
    b.x -= b.width / 5, b.y -= b.height / 3, b.width = b.width * 7 / 5, b.height = b.height * 5 / 3;
    b.x += x0;
    b = cv::Rect(b.x * k3, b.y * k3, b.width * k3, b.height * k3) &
        cv::Rect(0, 0, out.cols, out.rows);
    return out(b);
  };
  cv::Mat a = grow(bl, 0), b = grow(br, left.cols), both;
  if (a.rows != b.rows) cv::resize(b, b, cv::Size(b.cols * a.rows / std::max(1, b.rows), a.rows));
  cv::hconcat(a, b, both);
  cv::imwrite(
      std::string(dir) + "/scene_fit_" + std::to_string(seed) + "_" + std::to_string(k) + ".png",
      both);
}

struct FamilyResult {
  int fits = 0, right = 0, fitted = 0;
  double worst_fitted_mm = 0;
};

// Members first..first+count-1 of the scene family, frame 0 of each, `starts` starts 2 cm / 5°
// off; prints each miss and a line per member. `still` (or STEREOFLOW_SCENE_STILL=1) switches
// the rig vibration off: how much of the error is the pair's rig shift.
FamilyResult run_scene_family(int first, int count, int starts,
                              const OpeningFitter::Params& params = {}, bool still = false) {
  FamilyResult r;
  still = still || env_int("STEREOFLOW_SCENE_STILL", 0) != 0;
  for (int seed = first; seed < first + count; ++seed) {
    PouringScenario sc = pouring_family_member("water_path", static_cast<uint64_t>(seed));
    if (still) sc.vibration_px = sc.vibration_rotation_px = 0;
    PouringScene scene(sc, static_cast<uint64_t>(seed));
    const Rectifier rect(scene.calibration());
    cv::Mat raw, left, right_img;
    scene.render(Side::kLeft, 0, raw, false);
    rect.rectify(Side::kLeft, raw, left);
    scene.render(Side::kRight, 0, raw, false);
    rect.rectify(Side::kRight, raw, right_img);
    const PouringLayout& L = scene.layout();
    const cv::Vec3d c = L.receiver_centre_m + cv::Vec3d(0, 0, L.rim_height_m);
    const cv::Matx44d truth(1, 0, 0, c[0], 0, 1, 0, c[1], 0, 0, 1, c[2], 0, 0, 0, 1);
    const cv::Matx44d& Twc = scene.calibration().T_world_camera;
    const cv::Vec3d ray = cv::normalize(c - cv::Vec3d(Twc(0, 3), Twc(1, 3), Twc(2, 3)));
    OpeningFitter fitter(rect, Twc, params);
    fitter.set_images(left, right_img);
    const OpeningShape shape = OpeningShape::circle(L.receiver_radius_m);
    const char* dump_dir = std::getenv("STEREOFLOW_FAMILY_DUMP");
    int right_here = 0;
    for (int k = 0; k < starts; ++k) {
      const OpeningFit fit =
          fitter.fit(shape, testing::perturbed_start(truth, static_cast<uint32_t>(k)));
      const double e_mm = cv::norm(fit.centre_m - c) * 1000;
      const double along_mm = (fit.centre_m - c).dot(ray) * 1000;
      const double e_deg = std::acos(std::clamp(fit.axis[2], -1.0, 1.0)) * 180 / CV_PI;
      const bool ok = e_mm < 2.0 && e_deg < 1.0;
      ++r.fits;
      r.right += ok;
      right_here += ok;
      if (fit.fitted) ++r.fitted, r.worst_fitted_mm = std::max(r.worst_fitted_mm, e_mm);
      if (dump_dir && (!ok || !fit.fitted))
        dump_fit(dump_dir, seed, k, fitter, left, right_img, shape, truth, L.wall_m, fit);
      if (!ok || !fit.fitted)
        std::printf(
            "  member %d start %d: %.2f mm (%.2f along the ray) %.2f deg scale %.3f wall %.1f "
            "quality %.2f "
            "support %.2f margin %.3f fitted %d %s\n",
            seed, k, e_mm, along_mm, e_deg, fit.scale, fit.wall_m * 1000, fit.quality,
            fit.stereo_support, fit.margin, fit.fitted, fit.reason.c_str());
    }
    std::printf(
        "member %d: radius %.1f mm wall %.1f mm look %s liquid %d distance %.2f m: %d/%d right\n",
        seed, L.receiver_radius_m * 1000, L.wall_m * 1000, to_string(L.look), L.has_liquid,
        sc.rig.distance_m(), right_here, starts);
  }
  std::printf(
      "scene family %d..%d: %d/%d within 2 mm and 1deg (%.1f%%); %d fitted; worst fitted error "
      "%.2f mm\n",
      first, first + count - 1, r.right, r.fits, 100.0 * r.right / std::max(1, r.fits), r.fitted,
      r.worst_fitted_mm);
  return r;
}

// The scene's white and printed cups have a rolled lip: 5 mm of bright white on the outer
// wall below the rim, then a dark band. On the near side the rim's outer border has no
// contrast there and the lip's lower edge, 5 mm lower, is the edge next to it; the inside seen
// past the near rim (the liquid) lies next to its inner border. Weighted like the rest of the
// rim, the near side tilts the fit by 1-3°; with the near side's lower weight the fits are
// within 2 mm and 1°. Tuning members 2-5 (printed, white, printed, white), vibration off (it
// moves the depth by up to 2 mm on its own), 2 starts each.
TEST(OpeningFitSceneFamily, RolledLipCupsWithinTheBarWhenTheNearSideWeighsLess) {
  const FamilyResult weighted = run_scene_family(2, 4, 2, {}, true);
  OpeningFitter::Params even;
  even.near_side_weight = 1.0;
  const FamilyResult plain = run_scene_family(2, 4, 2, even, true);
  EXPECT_GE(weighted.right, 7) << "of " << weighted.fits;
  EXPECT_LT(weighted.worst_fitted_mm, 5.0);
  EXPECT_LE(plain.right, 4)
      << "the evenly weighted rim is no longer drawn off: the test lost its point";
}

// Tuning members (seeds < 1000) of the scene family: STEREOFLOW_FAMILY_FIRST / _COUNT /
// _STARTS choose them.
TEST(OpeningFitSceneFamily, TuningMembers) {
  const FamilyResult r =
      run_scene_family(env_int("STEREOFLOW_FAMILY_FIRST", 2), env_int("STEREOFLOW_FAMILY_COUNT", 3),
                       env_int("STEREOFLOW_FAMILY_STARTS", 3));
  EXPECT_LT(r.worst_fitted_mm, 5.0);
}

// Held-out members (seeds 1000+) of the scene family: cups of other radii, walls, colours,
// rooms and rigs. Frame 0 of each, 20 starts 2 cm / 5° off; prints the share within 2 mm and
// 1° and the worst error of a fit reported as fitted. STEREOFLOW_EXTENDED=1 runs it
// (STEREOFLOW_FAMILY_COUNT members, default 10).
TEST(OpeningFitSceneFamily, HeldOutMembers) {
  if (env_int("STEREOFLOW_EXTENDED", 0) == 0) GTEST_SKIP() << "set STEREOFLOW_EXTENDED=1";
  const FamilyResult r = run_scene_family(1000, env_int("STEREOFLOW_FAMILY_COUNT", 10), 20);
  EXPECT_GE(r.right, 0.95 * r.fits);
  EXPECT_LT(r.worst_fitted_mm, 5.0);
}

}  // namespace
}  // namespace stereoflow
