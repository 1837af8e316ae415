// Real imagery, static scene, shaking rig: Middlebury 2006 "Aloe" (opencv-doc), halved to
// 641x555 and cropped to 640x480, taken as a rig with f = 995 px and B = 0.19 m. Every frame
// both cameras are shifted by the same random sub-pixel offset (0.2 px RMS per axis, a camera
// rotation the base's odometry never sees) and get Gaussian noise (sigma 1.5 gray levels).
// Nothing in the scene moves, so any reported track is false: the bar is <= 1 % of the frames,
// with odometry saying "no motion" (true for the base) and with estimated ego-motion.
#include <algorithm>
#include <filesystem>
#include <iostream>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/depth_flow_pipeline.hpp"

namespace stereoflow {
namespace {

const std::string kDir = STEREOFLOW_OPENCV_DATA_DIR;
constexpr double kFocalPx = 995.0, kBaselineM = 0.19;
constexpr int kFrames = 90;
constexpr int64_t kFrameNs = 33'333'333;

struct AloeRig {
  cv::Mat left, right;  // halved gray views, full 641x555
};

bool load(AloeRig& a) {
  for (const char* f : {"aloeL.jpg", "aloeR.jpg"})
    if (!std::filesystem::exists(kDir + "/" + f)) return false;
  cv::Mat l = cv::imread(kDir + "/aloeL.jpg", cv::IMREAD_GRAYSCALE);
  cv::Mat r = cv::imread(kDir + "/aloeR.jpg", cv::IMREAD_GRAYSCALE);
  cv::resize(l, a.left, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
  cv::resize(r, a.right, cv::Size(), 0.5, 0.5, cv::INTER_AREA);
  return true;
}

// One frame of the shaking rig: the 640x480 window at the centre, shifted by (dx, dy), plus
// noise. Both views get the same shift (the rig moves as one body).
void shaken_frame(const AloeRig& a, double dx, double dy, double noise, std::mt19937& rng,
                  cv::Mat& left, cv::Mat& right) {
  const double ox = (a.left.cols - 640) / 2.0, oy = (a.left.rows - 480) / 2.0;
  const cv::Matx23d M(1, 0, -(ox + dx), 0, 1, -(oy + dy));
  cv::Mat noise_img(480, 640, CV_32F);
  std::normal_distribution<float> n(0.f, static_cast<float>(noise));
  for (int side = 0; side < 2; ++side) {
    cv::Mat warped;
    cv::warpAffine(side == 0 ? a.left : a.right, warped, M, cv::Size(640, 480), cv::INTER_LINEAR,
                   cv::BORDER_REFLECT);
    for (int v = 0; v < 480; ++v)
      for (int u = 0; u < 640; ++u) noise_img.at<float>(v, u) = n(rng);
    cv::Mat f;
    warped.convertTo(f, CV_32F);
    f += noise_img;
    f.convertTo(side == 0 ? left : right, CV_8U);  // saturating
  }
}

struct ShakeRun {
  int frames = 0, with_objects = 0;
  int refined = 0;           // frames whose odometry motion the image refined
  double max_correction_deg = 0.0;
};

ShakeRun run(const AloeRig& a, EgoMotion::Source source, double vibration_px, uint32_t seed,
        const DepthFlowPipeline::Params& base = {}) {
  DepthFlowPipeline::Params p = base;
  p.ego_motion.source = source;
  DepthFlowPipeline pipe(DisparityGeometry::pinhole(kFocalPx, 320.0, 240.0, kBaselineM), p);
  Odometry still;  // the base does not move: odometry says so, the camera shakes anyway
  std::mt19937 rng(seed);
  std::normal_distribution<double> shake(0.0, vibration_px);
  cv::Mat l, r;
  DepthFlowFrame out;
  ShakeRun res;
  for (int i = 0; i < kFrames; ++i) {
    const int64_t t = 1'000'000'000LL + i * kFrameNs;
    still.add_pose(t, cv::Matx44d::eye());
    const double dx = shake(rng), dy = shake(rng);
    shaken_frame(a, dx, dy, 1.5, rng, l, r);
    pipe.process(l, r, t, source == EgoMotion::Source::kEstimated ? nullptr : &still, out);
    if (!out.has_flow) continue;
    ++res.frames;
    res.with_objects += !out.objects.empty();
    res.refined += out.relative.refined;
    res.max_correction_deg = std::max(res.max_correction_deg, out.relative.correction_deg);
  }
  return res;
}

TEST(DepthFlowAloe, ShakingStaticRigWithOdometryReportsNoObject) {
  AloeRig a;
  if (!load(a)) GTEST_SKIP() << "opencv-doc Aloe images not found in " << kDir;
  const ShakeRun r = run(a, EgoMotion::Source::kOdometry, 0.2, 1);
  std::cout << "odometry: frames with a track " << r.with_objects << " of " << r.frames << "\n";
  EXPECT_EQ(r.frames, kFrames - 1);
  EXPECT_LE(r.with_objects, r.frames / 100);
  // The image corrected odometry's "no motion" by the shake: 0.2 px per axis at f = 995 px is
  // ~0.016 deg per axis and frame.
  EXPECT_GE(r.refined, r.frames * 9 / 10);
  EXPECT_GT(r.max_correction_deg, 0.01);
  EXPECT_LT(r.max_correction_deg, 0.2);
}

TEST(DepthFlowAloe, ShakingStaticRigWithEstimatedEgoMotionReportsNoObject) {
  AloeRig a;
  if (!load(a)) GTEST_SKIP() << "opencv-doc Aloe images not found in " << kDir;
  const ShakeRun r = run(a, EgoMotion::Source::kEstimated, 0.2, 2);
  std::cout << "estimated: frames with a track " << r.with_objects << " of " << r.frames << "\n";
  EXPECT_LE(r.with_objects, r.frames / 100);
}

}  // namespace
}  // namespace stereoflow
