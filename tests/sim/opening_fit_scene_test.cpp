// Opening fit on the synthetic pouring scene (its accuracy): the receiver's rim found
// from 2 cm and 5° away within 2 mm and 1°, and failure reported when it cannot be found.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/cup_scene.hpp"
#include "daemon/core/opening_fit.hpp"
#include "daemon/core/opening_fit_series.hpp"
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

// The daemon's FitOpening default (stereoflowctl fit-opening --pairs 3) and the frames between
// the pairs used here.
constexpr int kFamilyPairs = 3;
constexpr int kFamilyPairSpacing = 1;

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
  double worst_spread_mm = 0;  ///< largest spread of the pairs' centres (several pairs)
};

// Members first..first+count-1 of the scene family, `starts` starts 2 cm / 5° off each; prints
// each miss and a line per member. As the daemon's FitOpening does, each start is fitted on
// `pairs` image pairs (frames 0, spacing, 2 spacing, ...) and the fits combined
// (combine_opening_fits).
// `still` (or STEREOFLOW_SCENE_STILL=1) switches the rig vibration off: how much of the error
// is the pair's rig shift.
FamilyResult run_scene_family(int first, int count, int starts,
                              const OpeningFitter::Params& params = {}, bool still = false,
                              int pairs = kFamilyPairs, int spacing = kFamilyPairSpacing) {
  FamilyResult r;
  still = still || env_int("STEREOFLOW_SCENE_STILL", 0) != 0;
  pairs = std::max(1, pairs);
  spacing = std::max(1, spacing);
  for (int seed = first; seed < first + count; ++seed) {
    PouringScenario sc = pouring_family_member("water_path", static_cast<uint64_t>(seed));
    if (still) sc.vibration_px = sc.vibration_rotation_px = 0;
    PouringScene scene(sc, static_cast<uint64_t>(seed));
    const Rectifier rect(scene.calibration());
    const cv::Matx44d& Twc = scene.calibration().T_world_camera;
    std::vector<std::unique_ptr<OpeningFitter>> fitters;
    std::vector<cv::Mat> lefts(pairs), rights(pairs);
    cv::Mat raw;
    for (int p = 0; p < pairs; ++p) {
      scene.render(Side::kLeft, p * spacing, raw, false);
      rect.rectify(Side::kLeft, raw, lefts[p]);
      scene.render(Side::kRight, p * spacing, raw, false);
      rect.rectify(Side::kRight, raw, rights[p]);
      fitters.push_back(std::make_unique<OpeningFitter>(rect, Twc, params));
      fitters.back()->set_images(lefts[p], rights[p]);
    }
    const PouringLayout& L = scene.layout();
    const cv::Vec3d c = L.receiver_centre_m + cv::Vec3d(0, 0, L.rim_height_m);
    const cv::Matx44d truth(1, 0, 0, c[0], 0, 1, 0, c[1], 0, 0, 1, c[2], 0, 0, 0, 1);
    const cv::Vec3d ray = cv::normalize(c - cv::Vec3d(Twc(0, 3), Twc(1, 3), Twc(2, 3)));
    const OpeningShape shape = OpeningShape::circle(L.receiver_radius_m);
    const char* dump_dir = std::getenv("STEREOFLOW_FAMILY_DUMP");
    const bool verbose = env_int("STEREOFLOW_FAMILY_VERBOSE", 0) != 0;
    int right_here = 0;
    std::vector<OpeningFit> per_pair(pairs);
    for (int k = 0; k < starts; ++k) {
      const cv::Matx44d T0 = testing::perturbed_start(truth, static_cast<uint32_t>(k));
      for (int p = 0; p < pairs; ++p) per_pair[p] = fitters[p]->fit(shape, T0);
      const OpeningFit fit = pairs == 1 ? per_pair[0] : combine_opening_fits(per_pair);
      const double e_mm = cv::norm(fit.centre_m - c) * 1000;
      const double along_mm = (fit.centre_m - c).dot(ray) * 1000;
      const double e_deg = std::acos(std::clamp(fit.axis[2], -1.0, 1.0)) * 180 / CV_PI;
      const bool ok = e_mm < 2.0 && e_deg < 1.0;
      ++r.fits;
      r.right += ok;
      right_here += ok;
      r.worst_spread_mm = std::max(r.worst_spread_mm, fit.spread_centre_m * 1000);
      if (fit.fitted) ++r.fitted, r.worst_fitted_mm = std::max(r.worst_fitted_mm, e_mm);
      if (dump_dir && (!ok || !fit.fitted))
        dump_fit(dump_dir, seed, k, *fitters[0], lefts[0], rights[0], shape, truth, L.wall_m, fit);
      if (!ok || !fit.fitted || verbose) {
        std::printf(
            "  member %d start %d: %.2f mm (%.2f along the ray) %.2f deg scale %.3f wall %.1f "
            "quality %.2f support %.2f margin %.3f spread %.2f mm %.2f deg, %d pairs fitted %d "
            "%s\n",
            seed, k, e_mm, along_mm, e_deg, fit.scale, fit.wall_m * 1000, fit.quality,
            fit.stereo_support, fit.margin, fit.spread_centre_m * 1000, fit.spread_axis_deg,
            fit.pairs, fit.fitted, fit.reason.c_str());
        for (int p = 0; p < pairs; ++p) {
          const OpeningFit& f = per_pair[p];
          std::printf(
              "    pair %d: %.2f mm (%.2f along the ray) %.2f deg scale %.3f quality %.2f depth "
              "%d points +-%.2f mm fitted %d %s\n",
              p, cv::norm(f.centre_m - c) * 1000, (f.centre_m - c).dot(ray) * 1000,
              std::acos(std::clamp(f.axis[2], -1.0, 1.0)) * 180 / CV_PI, f.scale, f.quality,
              f.depth_points, f.depth_error_m * 1000, f.fitted, f.reason.c_str());
        }
      }
    }
    std::printf(
        "member %d: radius %.1f mm wall %.1f mm look %s liquid %d distance %.2f m: %d/%d right\n",
        seed, L.receiver_radius_m * 1000, L.wall_m * 1000, to_string(L.look), L.has_liquid,
        sc.rig.distance_m(), right_here, starts);
  }
  std::printf(
      "scene family %d..%d, %d pair(s) %d frames apart: %d/%d within 2 mm and 1deg (%.1f%%); %d "
      "fitted; worst fitted error %.2f mm; worst spread over pairs %.2f mm\n",
      first, first + count - 1, pairs, spacing, r.right, r.fits,
      100.0 * r.right / std::max(1, r.fits), r.fitted, r.worst_fitted_mm, r.worst_spread_mm);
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
  const FamilyResult weighted = run_scene_family(2, 4, 2, {}, true, 1);
  OpeningFitter::Params even;
  even.near_side_weight = 1.0;
  const FamilyResult plain = run_scene_family(2, 4, 2, even, true, 1);
  EXPECT_GE(weighted.right, 7) << "of " << weighted.fits;
  EXPECT_LT(weighted.worst_fitted_mm, 5.0);
  EXPECT_LE(plain.right, 4)
      << "the evenly weighted rim is no longer drawn off: the test lost its point";
}

// A dark cup with liquid (tuning member 12): its dark rim is as bright as the lit liquid seen
// past it, and the stereo points on the rim's sides mix its borders with edges at other
// depths; the stereo depth moves the rim 5 mm along the ray, quality 0.93, margin 1. The
// scatter of those points (the standard error of the rim's depth) refuses it; without that
// test it is trusted more than 5 mm off.
TEST(OpeningFitSceneFamily, DarkCupWithLiquidIsRefusedWhenTheRimsDepthScatters) {
  const FamilyResult guarded = run_scene_family(12, 1, 1, {}, false, 1);
  OpeningFitter::Params unguarded;
  unguarded.max_depth_error_m = 0;
  const FamilyResult plain = run_scene_family(12, 1, 1, unguarded, false, 1);
  EXPECT_EQ(guarded.fitted, 0) << "worst fitted " << guarded.worst_fitted_mm << " mm";
  ASSERT_EQ(plain.fitted, 1) << "without the depth test the fit is no longer trusted: the test "
                                "lost its point";
  EXPECT_GT(plain.worst_fitted_mm, 5.0) << "the fit is no longer wrong: the test lost its point";
}

// The pairs per fit and the frames between them: STEREOFLOW_FAMILY_PAIRS and
// STEREOFLOW_FAMILY_PAIR_SPACING (1: successive pairs, as the daemon takes them).
int family_pairs() { return env_int("STEREOFLOW_FAMILY_PAIRS", kFamilyPairs); }
int family_spacing() { return env_int("STEREOFLOW_FAMILY_PAIR_SPACING", kFamilyPairSpacing); }

// Tuning members (seeds < 1000) of the scene family: STEREOFLOW_FAMILY_FIRST / _COUNT /
// _STARTS choose them.
TEST(OpeningFitSceneFamily, TuningMembers) {
  const FamilyResult r = run_scene_family(
      env_int("STEREOFLOW_FAMILY_FIRST", 2), env_int("STEREOFLOW_FAMILY_COUNT", 3),
      env_int("STEREOFLOW_FAMILY_STARTS", 3), {}, false, family_pairs(), family_spacing());
  EXPECT_LT(r.worst_fitted_mm, 5.0);
}

// Held-out members (seeds 1000+) of the scene family: cups of other radii, walls, colours,
// rooms and rigs. 20 starts 2 cm / 5° off each, fitted on several pairs as the daemon does;
// prints the share within 2 mm and 1° and the worst error of a fit reported as fitted.
// STEREOFLOW_EXTENDED=1 runs it (STEREOFLOW_FAMILY_COUNT members, default 10).
TEST(OpeningFitSceneFamily, HeldOutMembers) {
  if (env_int("STEREOFLOW_EXTENDED", 0) == 0) GTEST_SKIP() << "set STEREOFLOW_EXTENDED=1";
  const FamilyResult r = run_scene_family(1000, env_int("STEREOFLOW_FAMILY_COUNT", 10), 20, {},
                                          false, family_pairs(), family_spacing());
  EXPECT_GE(r.right, 0.95 * r.fits);
  EXPECT_LT(r.worst_fitted_mm, 5.0);
}

}  // namespace
}  // namespace stereoflow
