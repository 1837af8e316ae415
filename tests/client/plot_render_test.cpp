// The Fig. 4 plot and Fig. 3 snapshot renderers (stereoflow_plot): pixels land where the
// data says, gaps stay empty, outputs have the documented sizes.
#include "plot_render.hpp"
#include "snapshot_render.hpp"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon_process.hpp"

namespace stereoflow::plot {
namespace {

// True when a pixel within `r` of `at` has colour `c` (within `tol` per channel).
bool has_color_near(const cv::Mat& img, cv::Point2d at, const cv::Scalar& c, int r = 2,
                    int tol = 40) {
  for (int dy = -r; dy <= r; ++dy) {
    for (int dx = -r; dx <= r; ++dx) {
      const cv::Point p(cvRound(at.x) + dx, cvRound(at.y) + dy);
      if (p.x < 0 || p.y < 0 || p.x >= img.cols || p.y >= img.rows) continue;
      const cv::Vec3b v = img.at<cv::Vec3b>(p);
      if (std::abs(v[0] - c[0]) <= tol && std::abs(v[1] - c[1]) <= tol &&
          std::abs(v[2] - c[2]) <= tol)
        return true;
    }
  }
  return false;
}

int count_color(const cv::Mat& img, const cv::Rect& roi, const cv::Scalar& c, int tol = 40) {
  int n = 0;
  for (int y = roi.y; y < roi.y + roi.height; ++y)
    for (int x = roi.x; x < roi.x + roi.width; ++x) {
      const cv::Vec3b v = img.at<cv::Vec3b>(y, x);
      n += std::abs(v[0] - c[0]) <= tol && std::abs(v[1] - c[1]) <= tol &&
           std::abs(v[2] - c[2]) <= tol;
    }
  return n;
}

TEST(NiceTicks, StepsOfOneTwoFive) {
  const auto t = nice_ticks(0.0, 1.0, 5);
  ASSERT_EQ(t.size(), 6u);
  EXPECT_NEAR(t[0], 0.0, 1e-12);
  EXPECT_NEAR(t[1], 0.2, 1e-12);
  EXPECT_NEAR(t.back(), 1.0, 1e-12);
  // The step is the smallest of 1, 2, 5 x 10^k that is at least range / target.
  const auto u = nice_ticks(-0.037, 0.052, 4);  // 0.022 -> 0.05
  ASSERT_EQ(u.size(), 2u);
  EXPECT_NEAR(u[0], 0.0, 1e-12);
  EXPECT_NEAR(u[1], 0.05, 1e-12);
  const auto w = nice_ticks(-0.037, 0.052, 8);  // 0.011 -> 0.02
  ASSERT_EQ(w.size(), 4u);
  EXPECT_NEAR(w.front(), -0.02, 1e-12);
  EXPECT_NEAR(w.back(), 0.04, 1e-12);
  EXPECT_TRUE(nice_ticks(1.0, 1.0).empty());
}

TEST(PlotFrame, MapsCornersOfTheDataRange) {
  PlotFrame f;
  f.area = {100, 50, 801, 401};
  f.x_min = 0, f.x_max = 10, f.y_min = -1, f.y_max = 1;
  EXPECT_NEAR(f.to_pixel(0, -1).x, 100, 1e-9);
  EXPECT_NEAR(f.to_pixel(0, -1).y, 450, 1e-9);
  EXPECT_NEAR(f.to_pixel(10, 1).x, 900, 1e-9);
  EXPECT_NEAR(f.to_pixel(10, 1).y, 50, 1e-9);
  EXPECT_NEAR(f.to_pixel(5, 0).y, 250, 1e-9);
}

// x = +20 mm, y = -10 mm relative to the target, no flow between 4 and 6 s.
std::vector<TrajectorySample> step_trajectory(const cv::Vec3d& target) {
  std::vector<TrajectorySample> s;
  for (int i = 0; i <= 100; ++i) {
    const double t = 100.0 + i * 0.1;  // absolute times: the plot starts at t0
    const bool flow = !(t > 104.0 && t < 106.0);
    s.push_back({t, flow, target + cv::Vec3d(0.02, -0.01, 0.05)});
  }
  return s;
}

TEST(TrajectoryPlot, LinesWhereFlowGapsWhereNot) {
  const cv::Vec3d target(0.1, 0.2, 0.09);
  TrajectoryPlotOptions o;
  o.target = target;
  o.plot.size = {900, 500};
  o.plot.y_range = std::make_pair(-0.03, 0.03);
  cv::Mat img;
  const PlotFrame f = render_trajectory_plot(step_trajectory(target), o, img);
  ASSERT_EQ(img.size(), cv::Size(900, 500));
  ASSERT_EQ(img.type(), CV_8UC3);
  EXPECT_NEAR(f.x_min, 0.0, 1e-9);
  EXPECT_NEAR(f.x_max, 10.0, 1e-9);

  // Relative x at +0.02 and y at -0.01 over the flow stretches.
  for (double t : {1.0, 2.5, 3.5, 7.0, 9.0}) {
    EXPECT_TRUE(has_color_near(img, f.to_pixel(t, 0.02), trajectory_color_x())) << "x at t=" << t;
    EXPECT_TRUE(has_color_near(img, f.to_pixel(t, -0.01), trajectory_color_y())) << "y at t=" << t;
  }
  // The gap (flow = 0 from 4 to 6 s) has no curve.
  for (double t : {4.5, 5.0, 5.5}) {
    EXPECT_FALSE(has_color_near(img, f.to_pixel(t, 0.02), trajectory_color_x(), 3)) << t;
    EXPECT_FALSE(has_color_near(img, f.to_pixel(t, -0.01), trajectory_color_y(), 3)) << t;
  }
  // Nowhere else: no x colour on the y line's height.
  EXPECT_FALSE(has_color_near(img, f.to_pixel(2.0, -0.01), trajectory_color_x(), 2, 30));

  // Axes, tick labels and the axis labels are drawn in the margins (dark pixels there).
  const cv::Rect left_margin(0, f.area.y, f.area.x - 1, f.area.height);
  const cv::Rect bottom_margin(f.area.x, f.area.y + f.area.height + 1, f.area.width,
                               img.rows - f.area.y - f.area.height - 1);
  EXPECT_GT(count_color(img, left_margin, cv::Scalar(40, 40, 40), 60), 100);
  EXPECT_GT(count_color(img, bottom_margin, cv::Scalar(40, 40, 40), 60), 100);
  // The legend shows both colours in the top-right corner of the data area.
  const cv::Rect legend(f.area.x + f.area.width - 200, f.area.y, 200, 70);
  EXPECT_GT(count_color(img, legend, trajectory_color_x(), 30), 20);
  EXPECT_GT(count_color(img, legend, trajectory_color_y(), 30), 20);
}

TEST(TrajectoryPlot, IsolatedSampleIsADotAndZIsOptional) {
  std::vector<TrajectorySample> s = {
      {0.0, false, {}}, {1.0, true, {0.01, 0.0, 0.3}}, {2.0, false, {}}, {3.0, false, {}}};
  TrajectoryPlotOptions o;
  o.plot.y_range = std::make_pair(-0.05, 0.05);
  o.include_z = false;
  cv::Mat img;
  PlotFrame f = render_trajectory_plot(s, o, img);
  EXPECT_TRUE(has_color_near(img, f.to_pixel(1.0, 0.01), trajectory_color_x(), 1));
  EXPECT_EQ(count_color(img, f.area, trajectory_color_z(), 30), 0);

  o.include_z = true;
  o.plot.y_range = std::make_pair(-0.05, 0.35);
  f = render_trajectory_plot(s, o, img);
  EXPECT_TRUE(has_color_near(img, f.to_pixel(1.0, 0.3), trajectory_color_z(), 1));
}

TEST(TrajectoryPlot, ReferenceLinesAtTheRim) {
  TrajectoryPlotOptions o;
  o.radius_m = 0.025;
  o.plot.y_range = std::make_pair(-0.04, 0.04);
  cv::Mat img;
  const auto samples = step_trajectory({0, 0, 0});
  const PlotFrame f = render_trajectory_plot(samples, o, img);
  // Dashed grey line at +r: some of its row's pixels are grey.
  const int row = cvRound(f.to_pixel(0, 0.025).y);
  int grey = 0;
  for (int x = f.area.x + 1; x < f.area.x + f.area.width - 1; ++x) {
    const cv::Vec3b v = img.at<cv::Vec3b>(row, x);
    grey += v[0] == 150 && v[1] == 150 && v[2] == 150;
  }
  EXPECT_GT(grey, f.area.width / 4);
}

TEST(WritePng, WritesAReadablePngWhateverTheName) {
  client::testing::TempDir dir;
  cv::Mat img(120, 200, CV_8UC3, cv::Scalar(1, 2, 3));
  const auto path = dir.path() / "plot.img";
  write_png(path, img);
  const cv::Mat back = cv::imread(path.string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(back.size(), img.size());
  EXPECT_EQ(cv::norm(back, img, cv::NORM_INF), 0.0);
  const std::string bytes = client::testing::read_file(path);
  EXPECT_EQ(bytes.substr(1, 3), "PNG");
  EXPECT_THROW(write_png(dir.path() / "no" / "such" / "dir.png", img), std::runtime_error);
}

// A pinhole rig looking down the world z axis from z = 1 m (rectified left = camera frame).
SnapshotScene test_scene() {
  SnapshotScene s;
  s.left = cv::Mat(240, 320, CV_8UC1, cv::Scalar(80));
  s.right = s.left.clone();
  s.flow_left = cv::Mat::zeros(240, 320, CV_8UC1);
  s.flow_right = s.flow_left.clone();
  s.p_left = cv::Matx34d(200, 0, 160, 0, 0, 200, 120, 0, 0, 0, 1, 0);
  s.p_right = cv::Matx34d(200, 0, 160, -200 * 0.1, 0, 200, 120, 0, 0, 0, 1, 0);
  // Camera frame: X_c = (x, -y, 1 - z) of the world (looking down).
  s.t_rectified_world = cv::Matx44d(1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 1, 0, 0, 0, 1);
  s.points_world = {{0.0f, 0.0f, 0.5f}, {0.05f, 0.0f, 0.5f}};
  s.roi_edges = box_outline({-0.1, -0.1, 0.0}, {0.1, 0.1, 0.2});
  s.flow = true;
  s.avg = {0.025, 0.05, 0.3};  // away from the points, so the marker covers none of them
  s.caption = "test";
  return s;
}

TEST(Snapshot, ThreeByTwoTilesOfTheImageSize) {
  cv::Mat out;
  const SnapshotLayout L = render_snapshot(test_scene(), out);
  EXPECT_EQ(out.size(), cv::Size(3 * 320, 2 * 240));
  EXPECT_EQ(L.tile, cv::Size(320, 240));
  EXPECT_EQ(L.view_x, cv::Rect(640, 240, 320, 240));

  cv::Mat none;
  render_snapshot(SnapshotScene{}, none);
  EXPECT_EQ(none.size(), cv::Size(3 * 640, 2 * 480));  // no images: 640x480 tiles
}

TEST(Snapshot, PointsAndRoiOutlineAreProjectedIntoBothImages) {
  const SnapshotScene s = test_scene();
  cv::Point2d px;
  // (0, 0, 0.5) is 0.5 m in front of the camera on its axis: the principal point.
  ASSERT_TRUE(project_point(s.p_left, s.t_rectified_world, {0, 0, 0.5}, px));
  EXPECT_NEAR(px.x, 160, 1e-9);
  EXPECT_NEAR(px.y, 120, 1e-9);
  EXPECT_FALSE(project_point(s.p_left, s.t_rectified_world, {0, 0, 1.5}, px));  // behind

  cv::Mat out;
  const SnapshotLayout L = render_snapshot(s, out);
  // The coloured points: x = 0 is the low end of the colour map (blue), x = 0.05 the high end.
  const cv::Scalar lo = color_for_x(0.0, 0.0, 0.05), hi = color_for_x(0.05, 0.0, 0.05);
  ASSERT_TRUE(project_point(s.p_left, s.t_rectified_world, {0.05, 0, 0.5}, px));
  EXPECT_NEAR(px.x, 180, 1e-9);
  EXPECT_TRUE(has_color_near(out, cv::Point2d(180, 120) + cv::Point2d(L.left.tl()), hi, 1, 20));
  EXPECT_TRUE(
      has_color_near(out, cv::Point2d(180, 120) + cv::Point2d(L.flow_left.tl()), hi, 1, 20));
  // In the right image the same point is shifted by the disparity f*B/Z = 200*0.1/0.5 = 40 px.
  ASSERT_TRUE(project_point(s.p_right, s.t_rectified_world, {0.0, 0, 0.5}, px));
  EXPECT_NEAR(px.x, 120, 1e-9);
  EXPECT_TRUE(has_color_near(out, cv::Point2d(120, 120) + cv::Point2d(L.right.tl()), lo, 1, 20));

  // ROI outline: the top face corner (0.1, 0.1, 0.2) is 0.8 m away: (185, 95) in the left image.
  ASSERT_TRUE(project_point(s.p_left, s.t_rectified_world, {0.1, 0.1, 0.2}, px));
  EXPECT_NEAR(px.x, 185, 1e-9);
  EXPECT_NEAR(px.y, 95, 1e-9);
  EXPECT_TRUE(has_color_near(out, px + cv::Point2d(L.left.tl()), cv::Scalar(0, 220, 255), 1, 60));

  // The 3D views draw the points too: along +y both are visible, along +x they coincide and
  // the one drawn last (x = 0.05) shows.
  EXPECT_GT(count_color(out, L.view_y, hi, 20), 6);
  EXPECT_GT(count_color(out, L.view_y, lo, 20), 6);
  EXPECT_GT(count_color(out, L.view_x, hi, 20), 6);
}

TEST(Snapshot, OutlinesOfConesAndBoxes) {
  const auto box = box_outline({0, 0, 0}, {1, 2, 3});
  ASSERT_EQ(box.size(), 12u);
  for (const auto& e : box) {
    const cv::Point3d d = e.b - e.a;
    // Each edge runs along exactly one axis.
    EXPECT_EQ((d.x != 0) + (d.y != 0) + (d.z != 0), 1);
  }
  const auto cone = cone_outline({0, 0, 0}, {0, 0, 2}, 45.0, 0.5, 4);
  ASSERT_EQ(cone.size(), 32u + 4u);
  for (const auto& e : cone) {
    // Every endpoint is the apex or on the base circle (z = 0.5, radius 0.5).
    for (const cv::Point3d& p : {e.a, e.b}) {
      if (p == cv::Point3d(0, 0, 0)) continue;
      EXPECT_NEAR(p.z, 0.5, 1e-12);
      EXPECT_NEAR(std::hypot(p.x, p.y), 0.5, 1e-12);
    }
  }
  EXPECT_TRUE(cone_outline({0, 0, 0}, {0, 0, 0}, 30, 0.2).empty());
}

}  // namespace
}  // namespace stereoflow::plot
