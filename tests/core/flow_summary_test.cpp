// Flow summary: flow flag, paper IV average below z_max, covariance, principal axis, width,
// length and image extents.
#include "daemon/core/flow_summary.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace stereoflow {
namespace {

Rectifier ideal_rectifier() {
  StereoCalibration c;
  c.image_size = {640, 480};
  c.K1 = cv::Matx33d(400, 0, 319.5, 0, 400, 239.5, 0, 0, 1);
  c.K2 = c.K1;
  return Rectifier(c);
}

TEST(FlowSummarizer, FlowNeedsTheMinimumNumberOfPoints) {
  const Rectifier rect = ideal_rectifier();
  FlowSummarizer::Params p;
  p.min_points = 5;
  const FlowSummarizer s(p);
  std::vector<cv::Point3f> pts(4, cv::Point3f(0, 0, 0.1f));
  FlowSummary out;
  s.process(pts, {}, rect, out);
  EXPECT_FALSE(out.flow);
  EXPECT_EQ(out.n_points, 4);
  pts.emplace_back(0.f, 0.f, 0.2f);
  s.process(pts, {}, rect, out);
  EXPECT_TRUE(out.flow);
  EXPECT_EQ(out.n_points, 5);
  s.process({}, {}, rect, out);
  EXPECT_FALSE(out.flow);
  EXPECT_EQ(out.n_points_avg, 0);
  EXPECT_EQ(out.avg, cv::Vec3d(0, 0, 0));
}

// Paper IV: the average leaves out points above z_max (the container, the operator).
TEST(FlowSummarizer, AverageOfThePointsBelowZMax) {
  const Rectifier rect = ideal_rectifier();
  FlowSummarizer::Params p;
  p.z_max_m = 0.10;
  const FlowSummarizer s(p);
  const std::vector<cv::Point3f> pts = {{0.01f, 0.02f, 0.00f},
                                        {0.03f, 0.00f, 0.05f},
                                        {0.02f, 0.01f, 0.09f},
                                        {0.50f, 0.50f, 0.15f},
                                        {0.40f, -0.3f, 0.30f}};
  FlowSummary out;
  s.process(pts, {}, rect, out);
  EXPECT_EQ(out.n_points, 5);
  EXPECT_EQ(out.n_points_avg, 3);
  EXPECT_NEAR(out.avg[0], 0.02, 1e-7);
  EXPECT_NEAR(out.avg[1], 0.01, 1e-7);
  EXPECT_NEAR(out.avg[2], 0.14 / 3, 1e-7);
  FlowSummarizer::Params band = p;
  band.z_min_m = 0.04;
  FlowSummarizer(band).process(pts, {}, rect, out);
  EXPECT_EQ(out.n_points_avg, 2);
  EXPECT_NEAR(out.avg[2], 0.07, 1e-7);
}

// Points above the band (a moving container) are not flow: with none inside the band there
// is no flow and no average, however many there are.
TEST(FlowSummarizer, PointsOutsideTheBandAreNotFlow) {
  const Rectifier rect = ideal_rectifier();
  FlowSummarizer::Params p;
  p.min_points = 3;
  p.z_max_m = 0.10;
  const FlowSummarizer s(p);
  std::vector<cv::Point3f> pts(50, cv::Point3f(0.1f, 0.1f, 0.25f));
  FlowSummary out;
  s.process(pts, {}, rect, out);
  EXPECT_EQ(out.n_points, 50);
  EXPECT_FALSE(out.flow);
  pts.insert(pts.end(), 3, cv::Point3f(0.f, 0.f, 0.05f));
  s.process(pts, {}, rect, out);
  EXPECT_TRUE(out.flow);
  EXPECT_NEAR(out.avg[2], 0.05, 1e-7);
}

// A vertical line of points: the flow direction is -z (downwards), the length is the line's
// and the width is ~0.
TEST(FlowSummarizer, PrincipalAxisOfAVerticalLineIsMinusZ) {
  const Rectifier rect = ideal_rectifier();
  std::vector<cv::Point3f> pts;
  for (int i = 0; i <= 100; ++i) pts.emplace_back(0.05f, -0.02f, 0.001f * i);
  FlowSummary out;
  FlowSummarizer().process(pts, {}, rect, out);
  EXPECT_NEAR(out.principal_axis[0], 0, 1e-6);
  EXPECT_NEAR(out.principal_axis[1], 0, 1e-6);
  EXPECT_NEAR(out.principal_axis[2], -1, 1e-6);
  EXPECT_NEAR(out.length_m, 0.1, 1e-6);
  EXPECT_NEAR(out.width_m, 0, 1e-5);
  EXPECT_NEAR(out.covariance(2, 2), 0.1 * 0.1 / 12 * 102 / 100, 2e-5);  // discrete uniform
}

// A slanted ribbon: Gaussian across (sigma 4 mm), uniform along a tilted direction, thin in
// the third: width = 2 sigma, the axis follows the tilt.
TEST(FlowSummarizer, WidthOfAGaussianRibbonMatchesItsSigma) {
  const Rectifier rect = ideal_rectifier();
  std::mt19937 rng(7);
  std::normal_distribution<double> across(0, 0.004), thin(0, 0.0005);
  std::uniform_real_distribution<double> along(-0.08, 0.08);
  const cv::Vec3d dir = cv::normalize(cv::Vec3d(0.3, 0.1, -1.0));
  const cv::Vec3d side = cv::normalize(dir.cross(cv::Vec3d(0, 0, 1)));
  const cv::Vec3d normal = dir.cross(side);
  const cv::Vec3d c(0.1, -0.05, 0.08);
  std::vector<cv::Point3f> pts;
  for (int i = 0; i < 20000; ++i) {
    const cv::Vec3d p = c + dir * along(rng) + side * across(rng) + normal * thin(rng);
    pts.emplace_back(static_cast<float>(p[0]), static_cast<float>(p[1]), static_cast<float>(p[2]));
  }
  FlowSummary out;
  FlowSummarizer().process(pts, {}, rect, out);
  EXPECT_NEAR(out.width_m, 2 * 0.004, 0.0002);
  EXPECT_NEAR(out.principal_axis.dot(dir), 1.0, 1e-4);  // oriented downwards like dir
  EXPECT_NEAR(out.length_m, 0.16, 0.005);
  EXPECT_NEAR(cv::norm(out.avg - c), 0, 0.001);
}

TEST(FlowSummarizer, ImageExtentsComeFromTheMatches) {
  const Rectifier rect = ideal_rectifier();
  const StereoMatches m = {{100, 50, 20.f}, {110, 60, 25.5f}, {105, 200, 22.f}};
  FlowSummary out;
  FlowSummarizer().process({}, m, rect, out);
  EXPECT_EQ(out.image_extent_left, cv::Rect(100, 50, 11, 151));
  // Right: u - d spans [80, 84.5] -> pixels 80..84.
  EXPECT_EQ(out.image_extent_right, cv::Rect(80, 50, 5, 151));
  FlowSummarizer().process({}, {}, rect, out);
  EXPECT_TRUE(out.image_extent_left.empty());
}

}  // namespace
}  // namespace stereoflow
