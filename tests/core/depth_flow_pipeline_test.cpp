#include "daemon/core/depth_flow_pipeline.hpp"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include <cstring>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

const DisparityGeometry kGeom = DisparityGeometry::pinhole(320.0, 160.0, 120.0, 0.12);

cv::Mat texture(int seed) {
  cv::Mat noise(240, 320 + 64, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 1.3);
  cv::normalize(noise, noise, 0, 255, cv::NORM_MINMAX);
  return noise;
}

// A fronto-parallel textured wall at disparity 16 (2.4 m); the wall slides by `shift_px`
// between frames (a lateral walker filling the view), the rig is still.
void pair(const cv::Mat& tex, double shift_px, cv::Mat& left, cv::Mat& right) {
  cv::Mat l, r;
  cv::warpAffine(tex, l, cv::Matx23d(1, 0, shift_px, 0, 1, 0), tex.size(), cv::INTER_CUBIC,
                 cv::BORDER_REFLECT);
  cv::warpAffine(tex, r, cv::Matx23d(1, 0, shift_px - 16.0, 0, 1, 0), tex.size(), cv::INTER_CUBIC,
                 cv::BORDER_REFLECT);
  left = l(cv::Rect(32, 0, 320, 240)).clone();
  right = r(cv::Rect(32, 0, 320, 240)).clone();
}

TEST(DepthFlowPipeline, FirstFrameDisparityThenMotion) {
  const cv::Mat tex = texture(1);
  DepthFlowPipeline::Params p;
  p.ego_motion.source = EgoMotion::Source::kOdometry;
  // The wall fills the view: only odometry taken as it is tells it from a rig motion (the
  // refinement would explain it as camera shake; depth_flow.md, Ego-motion).
  p.ego_motion.refine_odometry = false;
  DepthFlowPipeline pipe(kGeom, p);
  Odometry still;
  for (int i = 0; i < 10; ++i) still.add_pose(i * 33'333'333LL, cv::Matx44d::eye());
  DepthFlowFrame out;
  cv::Mat l, r;
  pair(tex, 0.0, l, r);
  pipe.process(l, r, 0, &still, out);
  EXPECT_FALSE(out.has_flow);
  EXPECT_NEAR(out.disparity_px.at<float>(120, 200), 16.f, 0.3f);

  const uchar* disp_data[2] = {nullptr, nullptr};
  for (int i = 1; i < 6; ++i) {
    pair(tex, 2.0 * i, l, r);  // 2 px/frame at 2.4 m = 0.45 m/s at 30 FPS
    pipe.process(l, r, i * 33'333'333LL, &still, out);
    ASSERT_TRUE(out.has_flow);
    EXPECT_GT(out.field.n_valid, 320 * 240 / 2);
    const cv::Vec3f v = out.relative.velocity_mps.at<cv::Vec3f>(120, 200);
    EXPECT_NEAR(v[0], 2.0 * 2.4 / 320.0 * 30.0, 0.05) << i;
    // Buffers alternate between two sets and are not reallocated.
    if (i >= 3) {
      EXPECT_EQ(out.disparity_px.data, disp_data[i % 2]);
    }
    disp_data[i % 2] = out.disparity_px.data;
  }
  EXPECT_FALSE(out.detections.empty());
  EXPECT_FALSE(out.objects.empty());  // confirmed after 3 detections
  EXPECT_GT(out.avoidance.potential, 0.f);
}

// Every call reports its stages' times (DepthFlowFrame::timings): the first frame has only a
// disparity, later ones every stage; the stages after disparity and flow run one after the
// other inside the call, so they fit in its total, and so does each of disparity and flow.
TEST(DepthFlowPipeline, ReportsPerStageTimings) {
  const cv::Mat tex = texture(4);
  DepthFlowPipeline::Params p;
  p.ego_motion.source = EgoMotion::Source::kEstimated;
  DepthFlowPipeline pipe(kGeom, p);
  DepthFlowFrame out;
  cv::Mat l, r;
  using T = DepthFlowTimings;
  EXPECT_STREQ(T::name(T::kDisparity), "disparity");
  EXPECT_STREQ(T::name(T::kObjects), "objects");
  EXPECT_STREQ(T::name(T::kAvoidance), "avoidance");
  for (int i = 0; i < 4; ++i) {
    pair(tex, 1.5 * i, l, r);
    pipe.process(l, r, i * 33'333'333LL, nullptr, out);
    const T& t = out.timings;
    EXPECT_GT(t.wall_ms[T::kDisparity], 0.0) << i;
    EXPECT_GT(t.cpu_ms[T::kDisparity], 0.0) << i;
    EXPECT_LE(t.wall_ms[T::kDisparity], t.total_ms) << i;
    EXPECT_LE(t.wall_ms[T::kFlow], t.total_ms) << i;
    if (i == 0) {
      for (int s = T::kFlow; s < T::kStages; ++s) EXPECT_EQ(t.wall_ms[s], 0.0) << T::name(s);
      continue;
    }
    double sequential = 0.0;
    for (int s = T::kFlow; s < T::kStages; ++s) {
      EXPECT_GT(t.wall_ms[s], 0.0) << T::name(s) << " frame " << i;
      EXPECT_GE(t.cpu_ms[s], 0.0) << T::name(s);
      if (s != T::kFlow) sequential += t.wall_ms[s];
    }
    EXPECT_LE(sequential, t.total_ms) << i;
  }
}

void expect_same_mat(const cv::Mat& a, const cv::Mat& b, const char* what, int frame) {
  ASSERT_EQ(a.size(), b.size()) << what << " frame " << frame;
  ASSERT_EQ(a.type(), b.type()) << what << " frame " << frame;
  if (a.empty()) return;
  // NORM_INF of the bitwise difference would hide NaN; compare bytes.
  for (int v = 0; v < a.rows; ++v)
    ASSERT_EQ(std::memcmp(a.ptr(v), b.ptr(v), a.cols * a.elemSize()), 0)
        << what << " frame " << frame << " row " << v;
}

// The default runs disparity and flow concurrently (and each of them its two passes); the
// output must be bit-identical to the serial order, frame after frame, with estimated
// ego-motion (RANSAC) and tracking downstream. Many frames: a race or a crash in a pool
// worker shows up here (and under TSan: scripts/build.sh --tsan).
// With odometry taken as it is (a still rig) the sliding wall is a moving object (detections,
// tracks, avoidance); with estimated ego-motion RANSAC explains it as the rig's motion (the
// refinement of odometry is the same estimate, seeded by odometry).
class DepthFlowPipelineParallel : public ::testing::TestWithParam<EgoMotion::Source> {};

TEST_P(DepthFlowPipelineParallel, ParallelStagesEqualSerial) {
  const cv::Mat tex = texture(3);
  const bool odometry = GetParam() == EgoMotion::Source::kOdometry;
  Odometry still;
  for (int i = 0; i < 50; ++i)
    still.add_pose(1'000'000'000LL + i * 33'333'333LL, cv::Matx44d::eye());
  DepthFlowPipeline::Params p;
  p.ego_motion.source = GetParam();
  p.ego_motion.refine_odometry = false;
  p.parallel_stages = false;
  p.disparity.parallel_passes = false;
  p.flow.parallel_directions = false;
  DepthFlowPipeline serial(kGeom, p);
  p.parallel_stages = true;
  p.disparity.parallel_passes = true;
  p.flow.parallel_directions = true;
  DepthFlowPipeline parallel(kGeom, p);
  ASSERT_TRUE(DepthFlowPipeline::Params{}.parallel_stages);  // the default is the parallel path
  DepthFlowFrame a, b;
  cv::Mat l, r;
  int detections = 0;
  for (int i = 0; i < 40; ++i) {
    pair(tex, 1.5 * (i % 20), l, r);  // a walker sliding, restarting every 20 frames
    const int64_t t = 1'000'000'000LL + i * 33'333'333LL;
    serial.process(l, r, t, odometry ? &still : nullptr, a);
    parallel.process(l, r, t, odometry ? &still : nullptr, b);
    ASSERT_EQ(a.has_flow, b.has_flow);
    expect_same_mat(a.disparity_px, b.disparity_px, "disparity", i);
    expect_same_mat(a.prev_disparity_px, b.prev_disparity_px, "prev disparity", i);
    if (!a.has_flow) continue;
    expect_same_mat(a.flow_px, b.flow_px, "flow", i);
    expect_same_mat(a.flow_valid, b.flow_valid, "flow valid", i);
    expect_same_mat(a.field.valid, b.field.valid, "field valid", i);
    expect_same_mat(a.field.position_m, b.field.position_m, "position", i);
    expect_same_mat(a.field.velocity_mps, b.field.velocity_mps, "velocity", i);
    expect_same_mat(a.relative.velocity_mps, b.relative.velocity_mps, "relative velocity", i);
    EXPECT_EQ(a.relative.inliers, b.relative.inliers) << i;
    EXPECT_EQ(a.relative.motion.t, b.relative.motion.t) << i;
    detections += !b.detections.empty();
    ASSERT_EQ(a.detections.size(), b.detections.size()) << i;
    for (size_t k = 0; k < a.detections.size(); ++k)
      EXPECT_EQ(a.detections[k].centroid_m, b.detections[k].centroid_m) << i;
    ASSERT_EQ(a.objects.size(), b.objects.size()) << i;
    EXPECT_EQ(a.avoidance.potential, b.avoidance.potential) << i;
    EXPECT_EQ(a.avoidance.gradient, b.avoidance.gradient) << i;
  }
  if (odometry)
    EXPECT_GT(detections, 20);
  else
    EXPECT_GT(b.relative.inliers, 0);
}

INSTANTIATE_TEST_SUITE_P(EgoSources, DepthFlowPipelineParallel,
                         ::testing::Values(EgoMotion::Source::kOdometry,
                                           EgoMotion::Source::kEstimated));

// The matcher searches the working range [min_depth_m, max_depth_m] of the rig by default:
// d = f B / z at both ends, the span rounded up to a multiple of 16; explicit values stay.
TEST(DepthFlowPipeline, DisparityRangeComesFromTheWorkingRange) {
  const DepthFlowPipeline::Params defaults;
  EXPECT_EQ(defaults.disparity.num_disparities, 0);
  EXPECT_EQ(defaults.disparity.min_disparity, -1);
  struct Rig {
    double f_px, baseline_m;
    int min_disparity, num_disparities;
  };
  // The walking scene's rig: fB = 57.6 px m, 15 m -> 3 px, 1 m -> 58 px: 3..66.
  // A rig with f = 995 px, B = 0.19 m: fB = 189.05, 15 m -> 12 px, 1 m -> 190 px: 12..203.
  for (const Rig& rig : {Rig{480.0, 0.12, 3, 64}, Rig{995.0, 0.19, 12, 192}}) {
    const DisparityGeometry g = DisparityGeometry::pinhole(rig.f_px, 320.0, 240.0, rig.baseline_m);
    const DepthFlowPipeline pipe(g, defaults);
    const Disparity::Params& d = pipe.params().disparity;
    EXPECT_EQ(d.min_disparity, rig.min_disparity) << rig.f_px;
    EXPECT_EQ(d.num_disparities, rig.num_disparities) << rig.f_px;
    // Both ends are seen: the nearest depth lies inside the search, the farthest at its start.
    const double fb = rig.f_px * rig.baseline_m;
    EXPECT_LE(fb / defaults.min_depth_m, d.min_disparity + d.num_disparities - 1);
    EXPECT_GE(fb / defaults.depth_flow.max_depth_m, d.min_disparity);
    // A nearer working range widens the search; explicit values are kept.
    DepthFlowPipeline::Params near = defaults;
    near.min_depth_m = 0.5;
    EXPECT_GT(DepthFlowPipeline::resolved(g, near).disparity.num_disparities, d.num_disparities);
    DepthFlowPipeline::Params fixed = defaults;
    fixed.disparity.num_disparities = 96;
    fixed.disparity.min_disparity = 0;
    EXPECT_EQ(DepthFlowPipeline::resolved(g, fixed).disparity.num_disparities, 96);
    EXPECT_EQ(DepthFlowPipeline::resolved(g, fixed).disparity.min_disparity, 0);
  }
  DepthFlowPipeline::Params bad = defaults;
  bad.min_depth_m = 20.0;  // beyond max_depth_m
  EXPECT_THROW(DepthFlowPipeline::resolved(kGeom, bad), InputError);
}

TEST(DepthFlowPipeline, TimeJumpRestartsTheChain) {
  const cv::Mat tex = texture(2);
  DepthFlowPipeline pipe(kGeom, DepthFlowPipeline::Params{});
  DepthFlowFrame out;
  cv::Mat l, r;
  pair(tex, 0.0, l, r);
  pipe.process(l, r, 1'000'000'000, nullptr, out);
  pipe.process(l, r, 1'033'333'333, nullptr, out);
  EXPECT_TRUE(out.has_flow);
  pipe.process(l, r, 5'000'000'000, nullptr, out);  // 4 s gap
  EXPECT_FALSE(out.has_flow);
  pipe.process(l, r, 4'000'000'000, nullptr, out);  // backwards in time
  EXPECT_FALSE(out.has_flow);
  EXPECT_THROW(pipe.process(l, cv::Mat(), 4'100'000'000, nullptr, out), InputError);
}

}  // namespace
}  // namespace stereoflow
