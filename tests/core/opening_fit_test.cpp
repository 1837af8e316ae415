#include "daemon/core/opening_fit.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "cup_scene.hpp"
#include "daemon/core/input_error.hpp"
#include "daemon/core/opening_fit_series.hpp"
#include "daemon/core/rectification.hpp"

namespace stereoflow {
namespace {

using testing::angle_deg;
using testing::Cup;
using testing::CupScene;

/// The truth pose moved by 2 cm and tilted by 5°, as the accuracy criterion.
cv::Matx44d perturbed(const cv::Matx44d& T, double shift_m, double tilt_deg) {
  const cv::Vec3d dir = cv::normalize(cv::Vec3d(1.0, -0.7, 0.5));
  cv::Matx33d dR;
  cv::Rodrigues(cv::normalize(cv::Vec3d(0.6, 0.8, 0.0)) * (tilt_deg * CV_PI / 180.0), dR);
  const cv::Matx33d R(T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1),
                      T(2, 2));
  const cv::Matx33d Rn = dR * R;
  const cv::Vec3d t = cv::Vec3d(T(0, 3), T(1, 3), T(2, 3)) + dir * shift_m;
  return {Rn(0, 0), Rn(0, 1), Rn(0, 2), t[0], Rn(1, 0), Rn(1, 1), Rn(1, 2), t[1],
          Rn(2, 0), Rn(2, 1), Rn(2, 2), t[2], 0,        0,        0,        1};
}

class OpeningFitTest : public ::testing::Test {
 protected:
  void render(const CupScene& scene) {
    rect_ = std::make_unique<Rectifier>(scene.calib);
    left_ = scene.render(*rect_, Side::kLeft, noise_seed_);
    right_ = scene.render(*rect_, Side::kRight, noise_seed_);
  }
  /// Fits `cup` of `scene` (rendered first) from start `k` of the 2 cm / 5° family.
  OpeningFit fit_cup(const CupScene& scene, uint32_t k, const Cup& cup,
                     OpeningShape* shape_out = nullptr) {
    OpeningFitter fitter(*rect_, scene.T_world_camera);
    fitter.set_images(left_, right_);
    const OpeningShape shape = shape_out ? *shape_out : OpeningShape::circle(cup.radius_m);
    return fitter.fit(shape, testing::perturbed_start(cup.T_world_container(), k));
  }
  /// Starts 0..n-1: each fitted, within 2 mm and 1° of the cup's rim.
  void expect_fitted_within_bar(const CupScene& scene, const Cup& cup, uint32_t n) {
    for (uint32_t k = 0; k < n; ++k) {
      const OpeningFit fit = fit_cup(scene, k, cup);
      EXPECT_TRUE(fit.fitted) << "start " << k << ": " << fit.reason;
      EXPECT_LT(cv::norm(fit.centre_m - cup.rim_centre()) * 1000, 2.0)
          << "start " << k << ": wall " << fit.wall_m << " scale " << fit.scale << " centre "
          << fit.centre_m << " truth " << cup.rim_centre();
      EXPECT_LT(angle_deg(fit.axis, cup.axis()), 1.0) << "start " << k;
    }
  }
  std::unique_ptr<Rectifier> rect_;
  cv::Mat left_, right_;
  uint32_t noise_seed_ = 1;
};

double centre_error_mm(const OpeningFit& fit, const Cup& cup) {
  return cv::norm(fit.centre_m - cup.rim_centre()) * 1000;
}

TEST_F(OpeningFitTest, FindsRimFromTwoCentimetresAndFiveDegreesAway) {
  for (double tilt : {0.0, 8.0}) {
    CupScene scene;
    scene.cups[0].tilt_deg = tilt;
    render(scene);
    OpeningFitter fitter(*rect_, scene.T_world_camera);
    fitter.set_images(left_, right_);
    const OpeningShape shape = OpeningShape::circle(scene.cups[0].radius_m);
    const cv::Matx44d start = perturbed(scene.cups[0].T_world_container(), 0.02, 5.0);
    const OpeningFit fit = fitter.fit(shape, start);
    EXPECT_TRUE(fit.fitted) << fit.reason;
    const double centre_err_mm = cv::norm(fit.centre_m - scene.cups[0].rim_centre()) * 1000;
    EXPECT_LT(centre_err_mm, 2.0) << "tilt " << tilt;
    EXPECT_LT(angle_deg(fit.axis, scene.cups[0].axis()), 1.0) << "tilt " << tilt;
    EXPECT_GT(fit.quality, fitter.params().min_quality);
    EXPECT_FALSE(fit.at_bound);
    EXPECT_GT(fit.matched_left, 0.8);
    EXPECT_GT(fit.matched_right, 0.8);
  }
}

TEST_F(OpeningFitTest, IsDeterministic) {
  CupScene scene;
  render(scene);
  OpeningFitter fitter(*rect_, scene.T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene.cups[0].radius_m);
  const cv::Matx44d start = perturbed(scene.cups[0].T_world_container(), 0.02, 5.0);
  const OpeningFit a = fitter.fit(shape, start);
  const OpeningFit b = fitter.fit(shape, start);
  EXPECT_EQ(a.centre_m, b.centre_m);
  EXPECT_EQ(a.axis, b.axis);
  EXPECT_EQ(a.evaluations, b.evaluations);
}

TEST_F(OpeningFitTest, TruthScoresHigherThanAnOffsetPose) {
  CupScene scene;
  render(scene);
  OpeningFitter fitter(*rect_, scene.T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene.cups[0].radius_m);
  double sl, sr, ml, mr, sl2, sr2, ml2, mr2;
  fitter.evaluate(shape, scene.cups[0].T_world_container(), true, sl, sr, ml, mr);
  fitter.evaluate(shape, perturbed(scene.cups[0].T_world_container(), 0.005, 0.0), true, sl2, sr2,
                  ml2, mr2);
  EXPECT_GT(sl + sr, sl2 + sr2);
  EXPECT_GT(ml, 0.9);
  EXPECT_GT(mr, 0.9);
}

TEST_F(OpeningFitTest, ReportsFailureWithoutTheRim) {
  CupScene scene;
  scene.cups.clear();
  render(scene);
  OpeningFitter fitter(*rect_, scene.T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene.cups[0].radius_m);
  const OpeningFit fit =
      fitter.fit(shape, perturbed(CupScene().cups[0].T_world_container(), 0.02, 5.0));
  EXPECT_FALSE(fit.fitted) << "quality " << fit.quality << " matched " << fit.matched_left;
  EXPECT_FALSE(fit.reason.empty());
}

TEST_F(OpeningFitTest, ReportsFailureWhenStartedFarOutsideTheBounds) {
  CupScene scene;
  render(scene);
  OpeningFitter fitter(*rect_, scene.T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene.cups[0].radius_m);
  // 25 cm away along the table: the true rim is 2.5x the translation bound away.
  cv::Matx44d start = scene.cups[0].T_world_container();
  start(0, 3) += 0.25;
  start(1, 3) += 0.05;
  const OpeningFit fit = fitter.fit(shape, start);
  EXPECT_FALSE(fit.fitted) << "centre " << fit.centre_m << " quality " << fit.quality;
  EXPECT_FALSE(fit.reason.empty());
}

TEST_F(OpeningFitTest, TensorScoreBeatsTheOriginalOnTexturedTable) {
  CupScene scene;
  render(scene);
  const OpeningShape shape = OpeningShape::circle(scene.cups[0].radius_m);
  const cv::Matx44d start = perturbed(scene.cups[0].T_world_container(), 0.02, 5.0);
  OpeningFitter::Params original;
  original.score = OpeningFitter::Score::kOriginal;
  original.sample_spacing_px = 0;  // vertices only, as the original
  OpeningFitter a(*rect_, scene.T_world_camera, original), b(*rect_, scene.T_world_camera);
  a.set_images(left_, right_);
  b.set_images(left_, right_);
  const OpeningShape shape20 = OpeningShape::circle(scene.cups[0].radius_m, 20);
  const double err_original = cv::norm(a.fit(shape20, start).centre_m - scene.cups[0].rim_centre());
  const double err_tensor = cv::norm(b.fit(shape, start).centre_m - scene.cups[0].rim_centre());
  EXPECT_LT(err_tensor, 0.002);
  EXPECT_LT(err_tensor, err_original);
}

// The rim's real structure (issue: fits on cups the fitter was not made on): a 4 mm wall
// (two borders), a liquid surface brighter than the inner wall: a concentric circle below the rim.
TEST_F(OpeningFitTest, CupWithLiquidInside) {
  CupScene scene;
  Cup& cup = scene.cups[0];
  cup.wall_m = 0.004;
  cup.fill_m = 0.7 * cup.height_m;
  cup.liquid_albedo = 0.6;
  render(scene);
  expect_fitted_within_bar(scene, cup, 3);
}

// A white cup on a light table: the outer border has almost no contrast, the inner one does.
TEST_F(OpeningFitTest, WhiteCupOnLightTable) {
  CupScene scene;
  scene.table = testing::Table::kLight;
  Cup& cup = scene.cups[0];
  cup.wall_m = 0.004;
  cup.outer_albedo = cup.rim_albedo = 0.9;
  cup.inner_albedo = 0.85;
  cup.fill_m = 0.5 * cup.height_m;
  cup.liquid_albedo = 0.3;
  render(scene);
  expect_fitted_within_bar(scene, cup, 3);
}

// A dark, empty cup on a light table: the cup's base (its outline on the table in front, the
// light bottom's edge behind) is a full circle of the rim's size and contrast, whereas the rim
// shows mostly its far half. The opening is the container's top end: without the climb up the
// axis (and with the near side weighted like the rest) some starts end on the base, 10 cm
// below; with it every start ends on the rim.
TEST_F(OpeningFitTest, DarkEmptyCupOnLightTableIsFittedAtTheRimNotTheBase) {
  // Family member 24 (a tuning member): radius 44 mm, wall 4.8 mm, empty, a printed mat beside.
  const CupScene scene = testing::random_cup_scene(24);
  const Cup& cup = scene.cups[0];
  ASSERT_LT(cup.outer_albedo, 0.3);
  ASSERT_EQ(scene.table, testing::Table::kLight);
  noise_seed_ = 24;
  render(scene);
  OpeningFitter::Params no_climb;
  no_climb.top_scan_max_m = 0;
  no_climb.near_side_weight = 1.0;  // the base's outline in front counts as much as the rim
  OpeningFitter plain(*rect_, scene.T_world_camera, no_climb), fitter(*rect_, scene.T_world_camera);
  plain.set_images(left_, right_);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(cup.radius_m);
  int on_base = 0;
  for (uint32_t k = 0; k < 3; ++k) {
    const cv::Matx44d start = testing::perturbed_start(cup.T_world_container(), k);
    const OpeningFit base = plain.fit(shape, start);
    on_base += (cup.rim_centre() - base.centre_m).dot(cup.axis()) > 0.05;
    const OpeningFit fit = fitter.fit(shape, start);
    // On the rim; its centre is about 2.3 mm off on this dark cup (opening_fit.md, "Not done").
    EXPECT_TRUE(fit.fitted) << "start " << k << ": " << fit.reason;
    EXPECT_LT(centre_error_mm(fit, cup), 3.0)
        << "start " << k << ": centre " << fit.centre_m << " truth " << cup.rim_centre();
    EXPECT_LT(angle_deg(fit.axis, cup.axis()), 1.0) << "start " << k;
  }
  EXPECT_GE(on_base, 1) << "the base no longer outscores the rim: the test lost its point";
}

// A printed cup with a printed mat beside it (stripes and a ring of about the cup's size):
// every fit reported as fitted is right, and most are fitted.
TEST_F(OpeningFitTest, PrintedMatBesideThePrintedCup) {
  CupScene scene;
  Cup& cup = scene.cups[0];
  cup.wall_m = 0.004;
  cup.printed = true;
  cup.outer_albedo = cup.rim_albedo = 0.9;
  scene.mat = true;
  scene.mat_half_m = 0.045;
  scene.mat_centre_m = {cup.base_m[0] + cup.radius_m + scene.mat_half_m + 0.005, cup.base_m[1]};
  scene.ring_radius_m = 0.04;
  render(scene);
  int fitted = 0;
  for (uint32_t k = 0; k < 4; ++k) {
    const OpeningFit fit = fit_cup(scene, k, cup);
    if (!fit.fitted) continue;
    ++fitted;
    EXPECT_LT(centre_error_mm(fit, cup), 2.0)
        << "start " << k << ": wall " << fit.wall_m << " scale " << fit.scale << " centre "
        << fit.centre_m << " truth " << cup.rim_centre();
    EXPECT_LT(angle_deg(fit.axis, cup.axis()), 1.0) << "start " << k;
  }
  EXPECT_GE(fitted, 3);
}

// Two identical cups side by side, the start between them: either could be the opening, so
// the fit must be refused as ambiguous (the margin over the other cup is about 0).
TEST_F(OpeningFitTest, TwoIdenticalCupsWithinTheBoundsAreAmbiguous) {
  CupScene scene;
  scene.light = cv::normalize(cv::Vec3d(0.0, -0.4, 1.0));
  Cup a;
  a.radius_m = 0.04;
  a.wall_m = 0.004;
  a.base_m = {0.02 - 0.05, 0.0, 0.0};
  Cup b = a;
  b.base_m = {0.02 + 0.05, 0.0, 0.0};
  scene.cups = {a, b};
  render(scene);
  cv::Matx44d start = a.T_world_container();
  start(0, 3) = 0.02;  // midway
  OpeningFitter fitter(*rect_, scene.T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningFit fit = fitter.fit(OpeningShape::circle(a.radius_m), start);
  EXPECT_FALSE(fit.fitted);
  EXPECT_EQ(fit.reason.rfind("ambiguous", 0), 0u) << fit.reason;
  EXPECT_LT(fit.margin, fitter.params().min_margin);
  EXPECT_GE(fit.modes, 2);
  // Each of the two poses is one of the cups.
  const double to_a = cv::norm(fit.centre_m - a.rim_centre()),
               to_b = cv::norm(fit.centre_m - b.rim_centre());
  EXPECT_LT(std::min(to_a, to_b), 0.003);
  const double rival_a = cv::norm(fit.competitor_centre_m - a.rim_centre());
  const double rival_b = cv::norm(fit.competitor_centre_m - b.rim_centre());
  EXPECT_LT(to_a < to_b ? rival_b : rival_a, 0.003);
}

// A wall thickness given with the shape is used as is (no search for the second border).
TEST_F(OpeningFitTest, UsesAGivenWallThickness) {
  CupScene scene;
  Cup& cup = scene.cups[0];
  cup.wall_m = 0.004;
  render(scene);
  OpeningShape shape = OpeningShape::circle(cup.radius_m);
  shape.wall_m = cup.wall_m;
  const OpeningFit fit = fit_cup(scene, 0, cup, &shape);
  EXPECT_TRUE(fit.fitted) << fit.reason;
  EXPECT_EQ(fit.wall_m, cup.wall_m);
  EXPECT_LT(centre_error_mm(fit, cup), 2.0);
  EXPECT_LT(angle_deg(fit.axis, cup.axis()), 1.0);
}

// Several pairs (different sensor noise) give one opening and a small spread; a pair that
// disagrees by more than the limit makes the combination unstable.
TEST_F(OpeningFitTest, CombinesSeveralPairsAndReportsTheSpread) {
  CupScene scene;
  Cup& cup = scene.cups[0];
  cup.wall_m = 0.004;
  std::vector<OpeningFit> fits;
  for (uint32_t pair = 1; pair <= 3; ++pair) {
    noise_seed_ = pair;
    render(scene);
    fits.push_back(fit_cup(scene, 0, cup));
    ASSERT_TRUE(fits.back().fitted) << fits.back().reason;
  }
  const OpeningFit all = combine_opening_fits(fits);
  EXPECT_TRUE(all.fitted) << all.reason;
  EXPECT_EQ(all.pairs, 3);
  EXPECT_GT(all.spread_centre_m, 0.0);
  EXPECT_LT(all.spread_centre_m, 0.001);
  EXPECT_LT(all.spread_axis_deg, 0.5);
  EXPECT_LT(centre_error_mm(all, cup), 2.0);
  const cv::Vec3d c(all.T_world_container(0, 3), all.T_world_container(1, 3),
                    all.T_world_container(2, 3));
  EXPECT_LT(cv::norm(c - all.centre_m), 1e-12);  // the pose carries the combined centre

  std::vector<OpeningFit> moved = fits;
  moved[2].centre_m += cv::Vec3d(0.006, 0, 0);
  const OpeningFit unstable = combine_opening_fits(moved);
  EXPECT_FALSE(unstable.fitted);
  EXPECT_EQ(unstable.reason.rfind("unstable over pairs", 0), 0u) << unstable.reason;
  EXPECT_GT(unstable.spread_centre_m, 0.002);

  std::vector<OpeningFit> failed = fits;
  failed[0].fitted = failed[1].fitted = false;
  failed[0].reason = "no rim";
  EXPECT_FALSE(combine_opening_fits(failed).fitted);
  EXPECT_THROW(combine_opening_fits({}), InputError);
}

// The combined axis is the pairs' mean, and the spread is measured from it: three pairs tilted
// -0.8, 0 and +0.8 degrees about x are one opening within the 1-degree limit, even when the
// medoid by centre is the tilted one (its own axis is 1.6 degrees from the other extreme).
TEST(OpeningFit, CombinedAxisIsTheMeanOfThePairsAxes) {
  std::vector<OpeningFit> fits;
  const double tilts_deg[] = {0.8, 0.0, -0.8};
  const double xs_m[] = {0.0, 0.0004, -0.0004};  // the +0.8 degree pair is the centre medoid
  for (int i = 0; i < 3; ++i) {
    OpeningFit f;
    f.fitted = true;
    f.quality = 0.9;
    cv::Matx33d R;
    cv::Rodrigues(cv::Vec3d(tilts_deg[i] * CV_PI / 180.0, 0, 0), R);
    // The polyline centroid sits 1 cm off the container origin, so turning must pivot on it.
    const cv::Vec3d centre_local(0.01, 0, 0), centre(0.1 + xs_m[i], 0.2, 0.09);
    const cv::Vec3d t = centre - R * centre_local;
    f.T_world_container = cv::Matx44d(R(0, 0), R(0, 1), R(0, 2), t[0], R(1, 0), R(1, 1), R(1, 2),
                                      t[1], R(2, 0), R(2, 1), R(2, 2), t[2], 0, 0, 0, 1);
    f.centre_m = centre;
    f.axis = cv::Vec3d(R(0, 2), R(1, 2), R(2, 2));
    fits.push_back(f);
  }
  const OpeningFit all = combine_opening_fits(fits);
  EXPECT_TRUE(all.fitted) << all.reason;
  EXPECT_NEAR(all.spread_axis_deg, 0.8, 1e-6);
  EXPECT_LT(angle_deg(all.axis, cv::Vec3d(0, 0, 1)), 1e-6);
  const cv::Matx33d R(
      all.T_world_container(0, 0), all.T_world_container(0, 1), all.T_world_container(0, 2),
      all.T_world_container(1, 0), all.T_world_container(1, 1), all.T_world_container(1, 2),
      all.T_world_container(2, 0), all.T_world_container(2, 1), all.T_world_container(2, 2));
  EXPECT_LT(cv::norm(R.t() * R - cv::Matx33d::eye()), 1e-12);  // still a rotation
  EXPECT_LT(cv::norm(cv::Vec3d(R(0, 2), R(1, 2), R(2, 2)) - all.axis),
            1e-12);  // the pose carries the axis
  // The pose carries the combined centre at the polyline centroid's place.
  const cv::Vec3d t(all.T_world_container(0, 3), all.T_world_container(1, 3),
                    all.T_world_container(2, 3));
  EXPECT_LT(cv::norm(R * cv::Vec3d(0.01, 0, 0) + t - all.centre_m), 1e-12);
  EXPECT_LT(cv::norm(all.centre_m - cv::Vec3d(0.1, 0.2, 0.09)), 1e-12);
}

TEST(OpeningFit, RelateToOpening) {
  const OpeningShape shape = OpeningShape::circle(0.05, 32);
  OpeningFit fit;
  fit.fitted = true;
  fit.T_world_container = cv::Matx44d(1, 0, 0, 0.1, 0, 1, 0, 0.2, 0, 0, 1, 0.09, 0, 0, 0, 1);
  fit.centre_m = {0.1, 0.2, 0.09};
  const OpeningRelative above = relate_to_opening(shape, fit, {0.11, 0.19, 0.15});
  EXPECT_TRUE(above.inside);
  EXPECT_NEAR(above.offset_m[0], 0.01, 1e-12);
  EXPECT_NEAR(above.offset_m[1], -0.01, 1e-12);
  EXPECT_NEAR(above.height_m, 0.06, 1e-12);
  EXPECT_NEAR(above.radial_m, std::sqrt(2.0) * 0.01, 1e-12);
  EXPECT_FALSE(relate_to_opening(shape, fit, {0.16, 0.2, 0.12}).inside);
  EXPECT_TRUE(relate_to_opening(shape, fit, {0.14, 0.2, 0.12}).inside);
}

TEST(OpeningFit, RejectsBadInput) {
  CupScene scene;
  const Rectifier rect(scene.calib);
  OpeningFitter fitter(rect, scene.T_world_camera);
  const OpeningShape shape = OpeningShape::circle(0.05);
  EXPECT_THROW(fitter.fit(shape, scene.cups[0].T_world_container()), InputError);
  EXPECT_THROW(OpeningShape::circle(0.05, 2), InputError);
  EXPECT_THROW(fitter.set_images(cv::Mat(), cv::Mat()), InputError);
  fitter.set_images(cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)),
                    cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)));
  OpeningShape two;
  two.polyline_m = {{0, 0, 0}, {1, 0, 0}};
  EXPECT_THROW(fitter.fit(two, scene.cups[0].T_world_container()), InputError);
  EXPECT_THROW(fitter.fit(shape, scene.cups[0].T_world_container(), OpeningBounds{0.0, 0.2}),
               InputError);
}

}  // namespace
}  // namespace stereoflow
