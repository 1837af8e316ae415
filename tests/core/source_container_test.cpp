// The source container's exclusion: its projected silhouette (hull + margins) in both rectified
// masks, its volume in the points, the keep tube below the spout, validation, and ROI volumes
// given in the container frame.
#include "daemon/core/source_container.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/rigid_transform.hpp"
#include "daemon/core/roi.hpp"
#include "daemon/core/roi_mask.hpp"
#include "tests/core/rectified_rig.hpp"

namespace stereoflow {
namespace {

using test::project;
using test::world_is_rectified;
StereoCalibration rig() { return test::rectified_test_rig(); }

cv::Matx44d pose(const cv::Vec3d& rvec, const cv::Vec3d& t) {
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  cv::Matx44d T = cv::Matx44d::eye();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T(r, c) = R.at<double>(r, c);
    T(r, 3) = t[r];
  }
  return T;
}

SourceContainerModel box_container() {
  SourceContainerModel c;
  c.shape = SourceContainerModel::Shape::kBox;
  c.box_min = {-0.04, -0.03, -0.06};
  c.box_max = {0.04, 0.03, 0.06};
  c.spout = {0.04, 0.0, 0.06};
  c.margin_px = 4;
  c.margin_m = 0.01;
  c.keep_radius_m = 0.015;
  c.exit_velocity = {0.3, 0.0, -0.05};
  return c;
}

SourceContainerModel cylinder_container() {
  SourceContainerModel c;
  c.shape = SourceContainerModel::Shape::kCylinder;
  c.radius_m = 0.035;
  c.z_min_m = -0.05;
  c.z_max_m = 0.07;
  c.spout = {0.035, 0.0, 0.07};
  c.margin_px = 3;
  c.margin_m = 0.005;
  c.keep_radius_m = 0.02;
  return c;
}

// The keep tube's surface, world frame, computed apart from the implementation: circles of
// keep_radius_m every 0.5 mm of the arc S + v t + g t²/2 (g along the world's -z) up to
// keep_length_m, each across the arc's tangent there.
std::vector<cv::Vec3d> tube_samples(const SourceContainerModel& c, const cv::Matx44d& T_wc) {
  const cv::Vec3d S = transform_point(T_wc, c.spout);
  const cv::Vec3d v = rotation_of(T_wc) * c.exit_velocity;
  std::vector<cv::Vec3d> out;
  double s = 0, t = 0, next = 0;
  cv::Vec3d prev = S;
  while (s <= c.keep_length_m) {
    const cv::Vec3d p = S + v * t + cv::Vec3d(0, 0, -0.5 * 9.81 * t * t);
    s += cv::norm(p - prev);
    prev = p;
    if (s >= next) {
      cv::Vec3d d = v + cv::Vec3d(0, 0, -9.81 * t);
      if (cv::norm(d) < 1e-9) d = {0, 0, -1};
      d = cv::normalize(d);
      const cv::Vec3d e1 =
          cv::normalize(d.cross(std::abs(d[0]) < 0.9 ? cv::Vec3d(1, 0, 0) : cv::Vec3d(0, 1, 0)));
      const cv::Vec3d e2 = d.cross(e1);
      for (int k = 0; k < 64; ++k) {
        const double a = 2 * CV_PI * k / 64;
        out.push_back(p + (e1 * std::cos(a) + e2 * std::sin(a)) * c.keep_radius_m);
      }
      next += 0.0005;
    }
    t += 1e-5;
  }
  return out;
}

// Surface samples of the grown shape, container frame (dense: their hull is the silhouette).
std::vector<cv::Vec3d> grown_samples(const SourceContainerModel& c) {
  std::vector<cv::Vec3d> s;
  const double m = c.margin_m;
  if (c.shape == SourceContainerModel::Shape::kBox) {
    for (int i = 0; i < 8; ++i)
      s.emplace_back(i & 1 ? c.box_max[0] + m : c.box_min[0] - m,
                     i & 2 ? c.box_max[1] + m : c.box_min[1] - m,
                     i & 4 ? c.box_max[2] + m : c.box_min[2] - m);
  } else {
    for (int k = 0; k < 720; ++k) {
      const double a = 2 * CV_PI * k / 720, r = c.radius_m + m;
      s.emplace_back(r * std::cos(a), r * std::sin(a), c.z_min_m - m);
      s.emplace_back(r * std::cos(a), r * std::sin(a), c.z_max_m + m);
    }
  }
  return s;
}

class SourceContainerTest : public ::testing::Test {
 protected:
  SourceContainerTest() : rect_(rig()), cut_(rect_), T_cam_(world_is_rectified(rect_)) {}

  // Cuts `c` at T_world_container from all-255 masks and checks each camera's mask against the
  // silhouette computed independently: every pixel whose centre lies more than one pixel
  // inside the hull grown by margin_px is cleared, every pixel more than one pixel outside is
  // kept, and the keep tube's image (the hull of its projection) stays: pixels more than a
  // pixel inside it are kept, those more than two pixels outside it are cut. Returns the
  // cleared pixels of the left mask.
  int check_silhouette(const SourceContainerModel& c, const cv::Matx44d& T_wc) {
    cut_.set(c);
    cv::Mat masks[2] = {cv::Mat(rect_.size(), CV_8UC1, cv::Scalar(255)),
                        cv::Mat(rect_.size(), CV_8UC1, cv::Scalar(255))};
    cut_.cut_masks(T_cam_, T_wc, masks[0], masks[1]);
    int cleared_left = 0;
    for (int cam = 0; cam < 2; ++cam) {
      const cv::Matx34d& P = cam == 0 ? rect_.P1() : rect_.P2();
      std::vector<cv::Point2f> px;
      for (const cv::Vec3d& p : grown_samples(c)) {
        const cv::Point2d q = project(P, transform_point(T_wc, p));  // world = rectified left
        px.emplace_back(static_cast<float>(q.x), static_cast<float>(q.y));
      }
      std::vector<cv::Point2f> hull;
      cv::convexHull(px, hull);
      std::vector<cv::Point2f> tube_px, tube_hull;
      for (const cv::Vec3d& p : tube_samples(c, T_wc)) {
        const cv::Point2d q = project(P, p);
        tube_px.emplace_back(static_cast<float>(q.x), static_cast<float>(q.y));
      }
      cv::convexHull(tube_px, tube_hull);
      int inside = 0, wrong_in = 0, wrong_out = 0, kept = 0;
      for (int y = 0; y < masks[cam].rows; ++y)
        for (int x = 0; x < masks[cam].cols; ++x) {
          const double d = cv::pointPolygonTest(
              hull, cv::Point2f(static_cast<float>(x), static_cast<float>(y)), true);
          const double to_tube = cv::pointPolygonTest(
              tube_hull, cv::Point2f(static_cast<float>(x), static_cast<float>(y)), true);
          const uint8_t v = masks[cam].at<uint8_t>(y, x);
          if (to_tube > 1) {
            EXPECT_EQ(v, 255) << "keep tube, camera " << cam << " at " << x << "," << y;
            ++kept;
            continue;
          }
          if (to_tube > -2) continue;  // the keep tube's own edge
          if (d > -(c.margin_px - 1)) {
            ++inside;
            wrong_in += v != 0;
          } else if (d < -(c.margin_px + 1)) {
            wrong_out += v != 255;
          }
        }
      EXPECT_GT(inside, 500) << cam;
      EXPECT_GT(kept, 20) << "the keep tube's image, camera " << cam;
      EXPECT_EQ(wrong_in, 0) << "silhouette pixels left in camera " << cam;
      EXPECT_EQ(wrong_out, 0) << "pixels beyond hull + margin cleared in camera " << cam;
      if (cam == 0) cleared_left = static_cast<int>(masks[0].total()) - cv::countNonZero(masks[0]);
    }
    return cleared_left;
  }

  Rectifier rect_;
  SourceContainerExclusion cut_;
  cv::Matx44d T_cam_;
};

TEST_F(SourceContainerTest, BoxSilhouetteIsTheHullPlusMarginsInBothCameras) {
  // Tilted, in front of the rig at 0.5 m.
  check_silhouette(box_container(), pose({0.3, -0.5, 0.2}, {0.02, -0.01, 0.5}));
}

TEST_F(SourceContainerTest, CylinderSilhouetteIsTheHullPlusMarginsInBothCameras) {
  check_silhouette(cylinder_container(), pose({1.2, 0.1, 0.0}, {-0.05, 0.03, 0.45}));
}

TEST_F(SourceContainerTest, MarginsGrowTheSilhouette) {
  SourceContainerModel c = box_container();
  const cv::Matx44d T = pose({0.3, -0.5, 0.2}, {0.02, -0.01, 0.5});
  c.margin_px = 0;
  c.margin_m = 0;
  const int bare = check_silhouette(c, T);
  c.margin_px = 8;
  const int px8 = check_silhouette(c, T);
  c.margin_m = 0.02;
  const int m2 = check_silhouette(c, T);
  EXPECT_GT(px8, bare + 500);
  EXPECT_GT(m2, px8 + 500);
}

TEST_F(SourceContainerTest, ContainerPartlyBehindTheNearPlaneClearsWhatIsInFront) {
  SourceContainerModel c = box_container();
  c.box_min = {-0.03, -0.03, -0.3};
  c.box_max = {0.03, 0.03, 0.3};
  c.spout = {0, 0, 0.3};
  // The box's long axis along the optical axis, from behind the camera to 0.3 m in front.
  cut_.set(c);
  cv::Mat l(rect_.size(), CV_8UC1, cv::Scalar(255)), r(rect_.size(), CV_8UC1, cv::Scalar(255));
  cut_.cut_masks(T_cam_, pose({0, 0, 0}, {0.1, 0.0, 0.0}), l, r);
  // The point on its axis 0.2 m in front of the camera is cleared; its far side image is not all.
  const cv::Point2d q = project(rect_.P1(), cv::Vec3d(0.1, 0, 0.2));
  EXPECT_EQ(l.at<uint8_t>(cvRound(q.y), cvRound(q.x)), 0);
  EXPECT_GT(cv::countNonZero(l), 1000);
}

TEST_F(SourceContainerTest, VolumeExcludesInsideAndMarginButKeepsTheTubeBelowTheSpout) {
  SourceContainerModel c = box_container();
  c.exit_velocity = {0, 0, 0};  // falls from rest: the tube hangs straight down
  c.keep_radius_m = 0.01;
  cut_.set(c);
  const cv::Matx44d T =
      pose({0.0, 0.0, CV_PI / 2}, {0.1, 0.2, 0.3});  // container x = world y, z = z
  auto world = [&](double x, double y, double z) { return transform_point(T, cv::Vec3d(x, y, z)); };
  EXPECT_TRUE(cut_.excludes(T, world(0, 0, 0)));
  EXPECT_TRUE(cut_.excludes(T, world(0.04 + 0.005, 0.0, -0.02)));   // within margin_m of a face
  EXPECT_FALSE(cut_.excludes(T, world(0.04 + 0.015, 0.0, -0.02)));  // beyond it
  EXPECT_FALSE(cut_.excludes(T, world(0.0, 0.0, 0.06 + 0.012)));
  EXPECT_TRUE(cut_.excludes(T, world(0.0, 0.0, 0.06 + 0.008)));
  EXPECT_FALSE(cut_.excludes(T, world(0.04, 0.0, 0.045)));  // 1.5 cm straight below the spout: kept
  EXPECT_FALSE(
      cut_.excludes(T, world(0.032, 0.0, 0.035)));          // 2.5 cm below, 8 mm off the axis: kept
  EXPECT_TRUE(cut_.excludes(T, world(0.04, 0.015, 0.06)));  // the lip 1.5 cm beside the spout
  EXPECT_TRUE(
      cut_.excludes(T, world(0.04, 0.0, 0.065)));  // 5 mm above the spout: behind the tube's start
  EXPECT_TRUE(cut_.excludes(T, world(0.04, 0.0, 0.06 - 0.034)));  // below the tube's end
  EXPECT_TRUE(cut_.excludes(T, world(0.02, 0.0, 0.04)));
  std::vector<cv::Point3f> pts;
  for (const cv::Vec3d& p : {world(0, 0, 0), world(0.2, 0, 0), world(0.04, 0, 0.055),
                             world(0, 0.029, 0), world(0.045, 0.01, 0.06)})
    pts.emplace_back(static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]));
  const cv::Point3f far = pts[1], below_spout = pts[2];
  cut_.filter_points(T, pts);
  ASSERT_EQ(pts.size(), 2u);
  EXPECT_EQ(pts[0], far);
  EXPECT_EQ(pts[1], below_spout);

  // Leaving at 0.5 m/s along the container's x, the stream's start arcs out along world y: the
  // point straight below the spout is the container's now, the arc's points are kept.
  c.exit_velocity = {0.5, 0, 0};
  cut_.set(c);
  EXPECT_TRUE(cut_.excludes(T, world(0.04, 0.0, 0.045)));
  for (const double t : {0.005, 0.015}) {  // on the arc, inside the grown box
    const cv::Vec3d p = transform_point(T, c.spout) + cv::Vec3d(0, 0.5 * t, -0.5 * 9.81 * t * t);
    EXPECT_FALSE(cut_.excludes(T, p)) << t;
    EXPECT_TRUE(cut_.excludes(T, p + cv::Vec3d(0.02, 0, 0))) << "2 cm beside the arc, t = " << t;
  }
  cut_.clear();
  EXPECT_FALSE(cut_.excludes(T, world(0, 0, 0)));
}

TEST_F(SourceContainerTest, CylinderVolumeIsRoundAndPrismFollowsItsPolygon) {
  cut_.set(cylinder_container());
  const cv::Matx44d I = cv::Matx44d::eye();
  const double r = 0.035 + 0.005;
  const double d = r / std::sqrt(2.0);
  EXPECT_TRUE(cut_.excludes(I, {0.99 * d, -0.99 * d, 0.0}));
  EXPECT_FALSE(cut_.excludes(
      I, {1.01 * d, -1.01 * d,
          0.0}));  // inside the circumscribed 32-gon's corner region, outside the circle
  SourceContainerModel p;
  p.shape = SourceContainerModel::Shape::kPrism;
  p.polygon = {{0, 0}, {0, 0.05}, {0.05, 0}};  // clockwise: either turn is accepted
  p.z_min_m = 0;
  p.z_max_m = 0.1;
  p.spout = {0, 0, 0.1};
  p.margin_m = 0;
  ASSERT_EQ(source_container_validate(p), "");
  cut_.set(p);
  EXPECT_TRUE(cut_.excludes(I, {0.01, 0.01, 0.02}));
  EXPECT_FALSE(cut_.excludes(I, {0.03, 0.03, 0.02}));  // beyond the hypotenuse
  EXPECT_FALSE(cut_.excludes(I, {0.01, 0.01, 0.11}));
}

TEST(SourceContainerValidate, NamesTheBadField) {
  auto msg = [](auto edit) {
    SourceContainerModel c = box_container();
    edit(c);
    return source_container_validate(c);
  };
  EXPECT_EQ(msg([](SourceContainerModel&) {}), "");
  EXPECT_EQ(source_container_validate(cylinder_container()), "");
  EXPECT_EQ(msg([](SourceContainerModel& c) { c.box_min[1] = NAN; }), "box.min: must be finite");
  EXPECT_EQ(msg([](SourceContainerModel& c) { c.box_max[2] = c.box_min[2]; }),
            "box: min must be < max (z)");
  EXPECT_EQ(msg([](SourceContainerModel& c) { c.spout[0] = INFINITY; }).rfind("spout:", 0), 0u);
  EXPECT_EQ(msg([](SourceContainerModel& c) { c.margin_px = -1; }).rfind("margin_px:", 0), 0u);
  EXPECT_EQ(msg([](SourceContainerModel& c) { c.margin_m = NAN; }).rfind("margin_m:", 0), 0u);
  EXPECT_EQ(msg([](SourceContainerModel& c) { c.keep_radius_m = 0; }).rfind("keep_radius_m:", 0),
            0u);
  EXPECT_EQ(msg([](SourceContainerModel& c) { c.keep_length_m = 0; }).rfind("keep_length_m:", 0),
            0u);
  EXPECT_EQ(msg([](SourceContainerModel& c) { c.keep_length_m = 1.5; }).rfind("keep_length_m:", 0),
            0u);
  EXPECT_EQ(
      msg([](SourceContainerModel& c) { c.exit_velocity[1] = NAN; }).rfind("exit_velocity:", 0),
      0u);
  EXPECT_EQ(msg([](SourceContainerModel& c) {
              c.exit_velocity = {0, 11, 0};
            }).rfind("exit_velocity:", 0),
            0u);
  EXPECT_EQ(msg([](SourceContainerModel& c) {
              c = cylinder_container();
              c.radius_m = 0;
            }).rfind("cylinder.radius_m:", 0),
            0u);
  EXPECT_EQ(msg([](SourceContainerModel& c) {
              c = cylinder_container();
              c.z_max_m = c.z_min_m - 0.01;
            }),
            "cylinder: z_max_m must be > z_min_m");
  auto prism = [&](std::vector<cv::Vec2d> poly) {
    return msg([&](SourceContainerModel& c) {
      c.shape = SourceContainerModel::Shape::kPrism;
      c.polygon = poly;
      c.z_min_m = 0;
      c.z_max_m = 0.1;
    });
  };
  EXPECT_EQ(prism({{0, 0}, {0.05, 0}, {0.05, 0.05}, {0, 0.05}}), "");
  EXPECT_EQ(prism({{0, 0}, {0.05, 0}}).rfind("prism.polygon:", 0), 0u);
  EXPECT_EQ(prism({{0, 0}, {0.05, 0}, {0.02, 0.01}, {0.05, 0.05}, {0, 0.05}})
                .rfind("prism.polygon: must be strictly convex", 0),
            0u);
  EXPECT_EQ(prism({{0, 0}, {0.05, 0}, {0.1, 0}, {0, 0.05}})
                .rfind("prism.polygon: must be strictly convex", 0),
            0u);
  // A pentagram turns the same way at every vertex but winds twice.
  std::vector<cv::Vec2d> star;
  for (int k = 0; k < 5; ++k)
    star.emplace_back(0.05 * std::cos(4 * CV_PI * k / 5), 0.05 * std::sin(4 * CV_PI * k / 5));
  EXPECT_EQ(prism(star).rfind("prism.polygon: must be a simple convex polygon", 0), 0u);
}

// A cone given in the container frame is the world cone at the container's pose, in the points
// and in the images; a box given there is axis-aligned in the container frame.
TEST(RoiContainerFrame, VolumesFollowTheContainerPose) {
  const cv::Matx44d T = pose({0.2, -0.4, 0.7}, {0.05, -0.02, 0.45});
  Roi in_container, in_world;
  RoiCone c{{0.01, 0.0, 0.05}, {0.3, 0.0, -1.0}, 15.0, 0.2, RoiApply::kBoth, RoiFrame::kContainer};
  in_container.cones.push_back(c);
  in_container.boxes.push_back(
      {{-0.02, -0.02, -0.1}, {0.02, 0.02, 0.0}, RoiApply::kBoth, RoiFrame::kContainer});
  in_container.T_world_container = T;
  in_world.cones.push_back(roi_cone_to_world(c, T));
  EXPECT_EQ(roi_validate(in_container), "");
  int in_cone = 0, in_box = 0;
  for (int k = 0; k < 4000; ++k) {
    const cv::Vec3d q(0.03 * std::sin(k * 0.37), 0.03 * std::cos(k * 0.91),
                      0.25 * std::sin(k * 0.13) - 0.05);
    const cv::Vec3d p = transform_point(T, q);
    const bool box =
        std::abs(q[0]) <= 0.02 && std::abs(q[1]) <= 0.02 && q[2] >= -0.1 && q[2] <= 0.0;
    const bool cone = roi_contains(in_world, p);
    in_cone += cone;
    in_box += box;
    ASSERT_EQ(roi_contains(in_container, p), cone || box) << k;
  }
  EXPECT_GT(in_cone, 50);
  EXPECT_GT(in_box, 50);
  // Images: the container-frame cone renders as the world cone.
  Rectifier rect(rig());
  RoiMaskRenderer renderer(rect);
  in_container.boxes.clear();
  cv::Mat a[2], b[2];
  renderer.render(in_container, world_is_rectified(rect), a[0], a[1]);
  renderer.render(in_world, world_is_rectified(rect), b[0], b[1]);
  for (int i = 0; i < 2; ++i) {
    EXPECT_GT(cv::countNonZero(a[i]), 1000);
    EXPECT_EQ(cv::norm(a[i], b[i], cv::NORM_L1), 0.0) << i;
  }
  // Without the pose the container frame is the world's: a different mask.
  in_container.T_world_container = cv::Matx44d::eye();
  renderer.render(in_container, world_is_rectified(rect), a[0], a[1]);
  EXPECT_GT(cv::norm(a[0], b[0], cv::NORM_L1), 1000.0);
}

}  // namespace
}  // namespace stereoflow
