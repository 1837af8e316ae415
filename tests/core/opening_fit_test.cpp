#include "daemon/core/opening_fit.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/rectification.hpp"

namespace stereoflow {
namespace {

/// A ray-traced test scene in rectified coordinates: a thin-walled cup (cylinder) standing on
/// a textured table, seen obliquely from above by a stereo rig. 2x2 supersampling keeps the
/// rim's image edges at sub-pixel truth.
struct CupScene {
  double radius_m = 0.05, height_m = 0.09, liquid_m = 0.03;
  cv::Vec3d base_m{0.01, -0.005, 0.0};  // cup base centre on the table
  double tilt_deg = 0.0;                 // cup tilted about world x (a cup on a wedge)
  bool draw_cup = true;

  StereoCalibration calib;
  cv::Matx44d T_world_camera;

  CupScene() {
    calib.image_size = {640, 480};
    calib.K1 = calib.K2 = cv::Matx33d(420, 0, 320, 0, 420, 240, 0, 0, 1);
    // A slightly non-parallel rig so that R1 is not the identity.
    cv::Matx33d R;
    cv::Rodrigues(cv::Vec3d(0.004, -0.012, 0.003), R);
    calib.R = R;
    calib.T = {-0.096, 0.001, 0.0005};
    const cv::Vec3d pos(0.02, -0.33, 0.42), target(0.0, 0.0, 0.06), up(0, 0, 1);
    const cv::Vec3d z = cv::normalize(target - pos);
    const cv::Vec3d x = cv::normalize(z.cross(up));
    const cv::Vec3d y = z.cross(x);
    T_world_camera = cv::Matx44d(x[0], y[0], z[0], pos[0], x[1], y[1], z[1], pos[1], x[2], y[2],
                                 z[2], pos[2], 0, 0, 0, 1);
    calib.T_world_camera = T_world_camera;
  }

  /// Rotation of the cup (its +z axis is the opening's axis).
  cv::Matx33d cup_rotation() const {
    cv::Matx33d R;
    cv::Rodrigues(cv::Vec3d(tilt_deg * CV_PI / 180.0, 0, 0), R);
    return R;
  }
  cv::Vec3d rim_centre() const { return base_m + cup_rotation() * cv::Vec3d(0, 0, height_m); }
  cv::Vec3d axis() const { return cup_rotation() * cv::Vec3d(0, 0, 1); }
  cv::Matx44d T_world_container() const {
    const cv::Matx33d R = cup_rotation();
    const cv::Vec3d c = rim_centre();
    return {R(0, 0), R(0, 1), R(0, 2), c[0], R(1, 0), R(1, 1), R(1, 2), c[1],
            R(2, 0), R(2, 1), R(2, 2), c[2], 0,       0,       0,       1};
  }

  /// Smooth shading plus a 3 cm checker of strong straight edges that a fit could latch onto.
  static double table_texture(double x, double y) {
    const double checker = std::sin(2 * CV_PI * x / 0.03) * std::sin(2 * CV_PI * y / 0.03) > 0 ? 25 : -25;
    return 120 + checker + 25 * std::sin(41 * x + 3 * std::sin(23 * y)) * std::cos(37 * y) +
           15 * std::sin(97 * x * y + 13 * x);
  }

  /// Shade of one ray (world origin o, direction d).
  double shade(const cv::Vec3d& o_w, const cv::Vec3d& d_w) const {
    // Into the cup frame (base at origin, axis +z).
    const cv::Matx33d Rt = cup_rotation().t();
    const cv::Vec3d o = Rt * (o_w - base_m), d = Rt * d_w;
    if (draw_cup) {
      const double a = d[0] * d[0] + d[1] * d[1];
      const double b = 2 * (o[0] * d[0] + o[1] * d[1]);
      const double c = o[0] * o[0] + o[1] * o[1] - radius_m * radius_m;
      const double disc = b * b - 4 * a * c;
      if (a > 1e-12 && disc > 0) {
        const double t1 = (-b - std::sqrt(disc)) / (2 * a), t2 = (-b + std::sqrt(disc)) / (2 * a);
        const double z1 = o[2] + t1 * d[2], z2 = o[2] + t2 * d[2];
        if (t1 > 0 && z1 >= 0 && z1 <= height_m) {
          // Outer wall: Lambert shading around the cylinder plus faint horizontal bands.
          const cv::Vec3d p = o + t1 * d;
          const double ang = std::atan2(p[1], p[0]);
          return 190 + 40 * std::cos(ang - 0.8) + 6 * std::sin(300 * p[2]);
        }
        if (t1 > 0 && z1 > height_m && z2 >= liquid_m && z2 <= height_m) {
          const cv::Vec3d p = o + t2 * d;
          return 70 + 15 * std::cos(std::atan2(p[1], p[0]) + 0.5);  // inner wall, darker
        }
        if (t1 > 0 && z1 > height_m && z2 < liquid_m && std::abs(d[2]) > 1e-12) {
          const double tl = (liquid_m - o[2]) / d[2];
          const cv::Vec3d p = o + tl * d;
          return 40 + 8 * std::sin(200 * p[0]);  // liquid surface
        }
      }
    }
    if (std::abs(d_w[2]) < 1e-12) return 0;
    const double t = -o_w[2] / d_w[2];
    if (t <= 0) return 0;
    const cv::Vec3d p = o_w + t * d_w;
    return table_texture(p[0], p[1]);
  }

  /// Renders the rectified image of `side` (what the Rectifier would output).
  cv::Mat render(const Rectifier& rect, Side side) const {
    const cv::Matx34d P = side == Side::kLeft ? rect.P1() : rect.P2();
    const double f = P(0, 0), cx = P(0, 2), cy = P(1, 2);
    const double bx = side == Side::kLeft ? 0.0 : -P(0, 3) / f;  // camera centre, rectified frame
    const cv::Matx33d R1t = rect.R1().t();
    const cv::Matx33d Rwc(T_world_camera(0, 0), T_world_camera(0, 1), T_world_camera(0, 2),
                          T_world_camera(1, 0), T_world_camera(1, 1), T_world_camera(1, 2),
                          T_world_camera(2, 0), T_world_camera(2, 1), T_world_camera(2, 2));
    const cv::Vec3d twc(T_world_camera(0, 3), T_world_camera(1, 3), T_world_camera(2, 3));
    const cv::Matx33d R_world_rect = Rwc * R1t;
    const cv::Vec3d origin = R_world_rect * cv::Vec3d(bx, 0, 0) + twc;
    cv::Mat img(rect.size(), CV_8UC1);
    for (int v = 0; v < img.rows; ++v)
      for (int u = 0; u < img.cols; ++u) {
        double sum = 0;
        for (int sy = 0; sy < 2; ++sy)
          for (int sx = 0; sx < 2; ++sx) {
            const cv::Vec3d dr((u - 0.25 + 0.5 * sx - cx) / f, (v - 0.25 + 0.5 * sy - cy) / f, 1.0);
            sum += shade(origin, R_world_rect * dr);
          }
        img.at<uchar>(v, u) = cv::saturate_cast<uchar>(sum / 4);
      }
    return img;
  }
};

double angle_deg(const cv::Vec3d& a, const cv::Vec3d& b) {
  return std::acos(std::clamp(a.dot(b) / (cv::norm(a) * cv::norm(b)), -1.0, 1.0)) * 180.0 / CV_PI;
}

/// The truth pose moved by 2 cm and tilted by 5°, as the accuracy criterion.
cv::Matx44d perturbed(const cv::Matx44d& T, double shift_m, double tilt_deg) {
  const cv::Vec3d dir = cv::normalize(cv::Vec3d(1.0, -0.7, 0.5));
  cv::Matx33d dR;
  cv::Rodrigues(cv::normalize(cv::Vec3d(0.6, 0.8, 0.0)) * (tilt_deg * CV_PI / 180.0), dR);
  const cv::Matx33d R(T(0, 0), T(0, 1), T(0, 2), T(1, 0), T(1, 1), T(1, 2), T(2, 0), T(2, 1), T(2, 2));
  const cv::Matx33d Rn = dR * R;
  const cv::Vec3d t = cv::Vec3d(T(0, 3), T(1, 3), T(2, 3)) + dir * shift_m;
  return {Rn(0, 0), Rn(0, 1), Rn(0, 2), t[0], Rn(1, 0), Rn(1, 1), Rn(1, 2), t[1],
          Rn(2, 0), Rn(2, 1), Rn(2, 2), t[2], 0,        0,        0,        1};
}

class OpeningFitTest : public ::testing::Test {
 protected:
  void render(const CupScene& scene) {
    rect_ = std::make_unique<Rectifier>(scene.calib);
    left_ = scene.render(*rect_, Side::kLeft);
    right_ = scene.render(*rect_, Side::kRight);
  }
  std::unique_ptr<Rectifier> rect_;
  cv::Mat left_, right_;
};

TEST_F(OpeningFitTest, FindsRimFromTwoCentimetresAndFiveDegreesAway) {
  for (double tilt : {0.0, 8.0}) {
    CupScene scene;
    scene.tilt_deg = tilt;
    render(scene);
    OpeningFitter fitter(*rect_, scene.T_world_camera);
    fitter.set_images(left_, right_);
    const OpeningShape shape = OpeningShape::circle(scene.radius_m);
    const cv::Matx44d start = perturbed(scene.T_world_container(), 0.02, 5.0);
    const OpeningFit fit = fitter.fit(shape, start);
    EXPECT_TRUE(fit.fitted) << fit.reason;
    const double centre_err_mm = cv::norm(fit.centre_m - scene.rim_centre()) * 1000;
    EXPECT_LT(centre_err_mm, 2.0) << "tilt " << tilt;
    EXPECT_LT(angle_deg(fit.axis, scene.axis()), 1.0) << "tilt " << tilt;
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
  const OpeningShape shape = OpeningShape::circle(scene.radius_m);
  const cv::Matx44d start = perturbed(scene.T_world_container(), 0.02, 5.0);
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
  const OpeningShape shape = OpeningShape::circle(scene.radius_m);
  double sl, sr, ml, mr, sl2, sr2, ml2, mr2;
  fitter.evaluate(shape, scene.T_world_container(), true, sl, sr, ml, mr);
  fitter.evaluate(shape, perturbed(scene.T_world_container(), 0.005, 0.0), true, sl2, sr2, ml2, mr2);
  EXPECT_GT(sl + sr, sl2 + sr2);
  EXPECT_GT(ml, 0.9);
  EXPECT_GT(mr, 0.9);
}

TEST_F(OpeningFitTest, ReportsFailureWithoutTheRim) {
  CupScene scene;
  scene.draw_cup = false;
  render(scene);
  OpeningFitter fitter(*rect_, scene.T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene.radius_m);
  const OpeningFit fit = fitter.fit(shape, perturbed(CupScene().T_world_container(), 0.02, 5.0));
  EXPECT_FALSE(fit.fitted) << "quality " << fit.quality << " matched " << fit.matched_left;
  EXPECT_FALSE(fit.reason.empty());
}

TEST_F(OpeningFitTest, ReportsFailureWhenStartedFarOutsideTheBounds) {
  CupScene scene;
  render(scene);
  OpeningFitter fitter(*rect_, scene.T_world_camera);
  fitter.set_images(left_, right_);
  const OpeningShape shape = OpeningShape::circle(scene.radius_m);
  // 25 cm away along the table: the true rim is 2.5x the translation bound away.
  cv::Matx44d start = scene.T_world_container();
  start(0, 3) += 0.25;
  start(1, 3) += 0.05;
  const OpeningFit fit = fitter.fit(shape, start);
  EXPECT_FALSE(fit.fitted) << "centre " << fit.centre_m << " quality " << fit.quality;
  EXPECT_FALSE(fit.reason.empty());
}

TEST_F(OpeningFitTest, TensorScoreBeatsTheOriginalOnTexturedTable) {
  CupScene scene;
  render(scene);
  const OpeningShape shape = OpeningShape::circle(scene.radius_m);
  const cv::Matx44d start = perturbed(scene.T_world_container(), 0.02, 5.0);
  OpeningFitter::Params original;
  original.score = OpeningFitter::Score::kOriginal;
  original.sample_spacing_px = 0;  // vertices only, as the original
  OpeningFitter a(*rect_, scene.T_world_camera, original), b(*rect_, scene.T_world_camera);
  a.set_images(left_, right_);
  b.set_images(left_, right_);
  const OpeningShape shape20 = OpeningShape::circle(scene.radius_m, 20);
  const double err_original = cv::norm(a.fit(shape20, start).centre_m - scene.rim_centre());
  const double err_tensor = cv::norm(b.fit(shape, start).centre_m - scene.rim_centre());
  EXPECT_LT(err_tensor, 0.002);
  EXPECT_LT(err_tensor, err_original);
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
  EXPECT_THROW(fitter.fit(shape, scene.T_world_container()), InputError);
  EXPECT_THROW(OpeningShape::circle(0.05, 2), InputError);
  EXPECT_THROW(fitter.set_images(cv::Mat(), cv::Mat()), InputError);
  fitter.set_images(cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)), cv::Mat(480, 640, CV_8UC1, cv::Scalar(0)));
  OpeningShape two;
  two.polyline_m = {{0, 0, 0}, {1, 0, 0}};
  EXPECT_THROW(fitter.fit(two, scene.T_world_container()), InputError);
  EXPECT_THROW(fitter.fit(shape, scene.T_world_container(), OpeningBounds{0.0, 0.2}), InputError);
}

}  // namespace
}  // namespace stereoflow
