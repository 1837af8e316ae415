#include "daemon/core/depth_flow.hpp"

#include <gtest/gtest.h>

#include "daemon/core/disparity.hpp"
#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

const DisparityGeometry kGeom = DisparityGeometry::pinhole(500.0, 160.0, 120.0, 0.1);

TEST(DepthFlow, TriangulatesBothEndpointsForApproachingPlane) {
  // A plane approaches: disparity 10 px (5 m) at t-1, 12.5 px (4 m) at t, no image motion.
  const cv::Size size(320, 240);
  cv::Mat d_prev(size, CV_32F, cv::Scalar(10.0)), d_t(size, CV_32F, cv::Scalar(12.5));
  cv::Mat flow(size, CV_32FC2, cv::Scalar(0, 0));
  DepthFlow df(kGeom);
  DepthFlowField out;
  df.process(d_t, d_prev, flow, cv::Mat(), 0.5, out);
  EXPECT_EQ(out.n_valid, size.area());
  const cv::Vec3f mv = out.motion_px.at<cv::Vec3f>(120, 160);
  EXPECT_FLOAT_EQ(mv[2], 2.5f);  // the paper's d(P_t) - d(P_{t-1})
  const cv::Vec3f p = out.position_m.at<cv::Vec3f>(120, 160);
  EXPECT_NEAR(p[2], 4.0f, 1e-5f);
  // Exactly -1 m in 0.5 s: a linearised dZ = -Z^2/(fB) dd would say -1.25 m.
  EXPECT_NEAR(out.velocity_mps.at<cv::Vec3f>(120, 160)[2], -2.0f, 1e-4f);
}

TEST(DepthFlow, LateralMotionFromFlow) {
  const cv::Size size(320, 240);
  cv::Mat d(size, CV_32F, cv::Scalar(20.0));            // 2.5 m
  cv::Mat flow(size, CV_32FC2, cv::Scalar(-4.0, 0.0));  // content moved +4 px
  DepthFlow df(kGeom);
  DepthFlowField out;
  df.process(d, d, flow, cv::Mat(), 1.0 / 30.0, out);
  const cv::Vec3f v = out.velocity_mps.at<cv::Vec3f>(100, 100);
  EXPECT_NEAR(v[0], 4.0 * 2.5 / 500.0 * 30.0, 1e-4);  // 0.6 m/s to the right
  EXPECT_NEAR(v[1], 0.0, 1e-5);
  EXPECT_NEAR(v[2], 0.0, 1e-5);
  EXPECT_FLOAT_EQ(out.motion_px.at<cv::Vec3f>(100, 100)[0], 4.0f);
  // The matches of the 4 leftmost columns fall outside the image.
  EXPECT_EQ(out.valid.at<uint8_t>(50, 2), 0);
  EXPECT_EQ(out.valid.at<uint8_t>(50, 4), 255);
}

TEST(DepthFlow, NoBlurAcrossDepthEdges) {
  // At t-1 a depth edge between columns 99 (d = 40) and 100 (d = 10); the flow lands half-way.
  const cv::Size size(200, 100);
  cv::Mat d_prev(size, CV_32F, cv::Scalar(10.0));
  d_prev.colRange(0, 100).setTo(40.0);
  cv::Mat d_t(size, CV_32F, cv::Scalar(10.0));
  cv::Mat flow(size, CV_32FC2, cv::Scalar(0.5, 0.0));
  for (auto sampling : {DepthFlow::Sampling::kEdgeAware, DepthFlow::Sampling::kNearest}) {
    DepthFlow::Params p;
    p.sampling = sampling;
    p.max_disparity_change_px = 100.f;
    p.max_speed_mps = 1000.f;
    DepthFlow df(kGeom, p);
    DepthFlowField out;
    df.process(d_t, d_prev, flow, cv::Mat(), 0.1, out);
    const float dd = out.motion_px.at<cv::Vec3f>(50, 99)[2];
    // Either surface's disparity, never the blend (which would be 25 and invent motion).
    EXPECT_TRUE(std::abs(dd) < 1e-4f || std::abs(dd - (10.f - 40.f)) < 1e-4f) << dd;
  }
  // Away from the edge the edge-aware sampler interpolates.
  cv::Mat ramp(size, CV_32F);
  for (int u = 0; u < size.width; ++u) ramp.col(u).setTo(10.0 + 0.01 * u);
  DepthFlow df(kGeom);
  DepthFlowField out;
  df.process(ramp, ramp, flow, cv::Mat(), 0.1, out);
  EXPECT_NEAR(out.motion_px.at<cv::Vec3f>(50, 50)[2], -0.005f, 1e-4f);
}

TEST(DepthFlow, ConsistencyMasksPropagate) {
  const cv::Size size(64, 48);
  cv::Mat d(size, CV_32F, cv::Scalar(20.0));
  cv::Mat d_prev = d.clone();
  d.at<float>(10, 10) = kInvalidDisparity;       // left-right check failed at t
  d_prev.at<float>(20, 20) = kInvalidDisparity;  // ... at t-1
  d_prev.at<float>(30, 30) = 2.0f;               // implausible jump (18 px)
  cv::Mat flow(size, CV_32FC2, cv::Scalar(0, 0));
  cv::Mat fvalid(size, CV_8UC1, cv::Scalar(255));
  fvalid.at<uint8_t>(40, 40) = 0;  // forward-backward check failed
  DepthFlow df(kGeom);
  DepthFlowField out;
  df.process(d, d_prev, flow, fvalid, 0.1, out);
  EXPECT_EQ(out.valid.at<uint8_t>(10, 10), 0);
  EXPECT_EQ(out.valid.at<uint8_t>(20, 20), 0);
  EXPECT_EQ(out.valid.at<uint8_t>(30, 30), 0);
  EXPECT_EQ(out.valid.at<uint8_t>(40, 40), 0);
  EXPECT_EQ(out.n_valid, size.area() - 4);
}

TEST(DepthFlow, GeometryProjectInvertsTriangulate) {
  const cv::Vec3f p = kGeom.triangulate(37.5f, 80.25f, 7.5f);
  float u, v, d;
  ASSERT_TRUE(kGeom.project(p, u, v, d));
  EXPECT_NEAR(u, 37.5f, 1e-3f);
  EXPECT_NEAR(v, 80.25f, 1e-3f);
  EXPECT_NEAR(d, 7.5f, 1e-4f);
  EXPECT_NEAR(kGeom.baseline_m(), 0.1, 1e-12);
}

TEST(DepthFlow, BadInputThrows) {
  DepthFlow df(kGeom);
  DepthFlowField out;
  cv::Mat d(10, 10, CV_32F, cv::Scalar(5)), f(10, 10, CV_32FC2, cv::Scalar(0, 0));
  EXPECT_THROW(df.process(d, d, f, cv::Mat(), 0.0, out), InputError);
  EXPECT_THROW(df.process(d, cv::Mat(10, 11, CV_32F), f, cv::Mat(), 0.1, out), InputError);
  EXPECT_THROW(df.process(d, d, cv::Mat(10, 10, CV_32F), cv::Mat(), 0.1, out), InputError);
}

}  // namespace
}  // namespace stereoflow
