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

// A large untextured poster on the back wall (a third of the image width, a quarter of its
// area), pasted into both views at one disparity (halved scale) so that it shakes with the
// scene: a shading ramp and a faint, blurred print pattern whose gradients stay below those of
// the camera noise (sigma 1.5). Stereo and flow match mostly noise there, and they follow the
// shake differently from the textured scene around it.
void paste_poster(AloeRig& a) {
  constexpr int kW = 200, kH = 150, kLeftX = 360, kTopY = 60, kDisparity = 28;
  cv::Mat print(kH / 4 + 1, kW / 4 + 1, CV_32F), blurred;
  cv::RNG rng(5);
  rng.fill(print, cv::RNG::NORMAL, 0, 3.0);
  cv::resize(print, blurred, cv::Size(kW, kH), 0, 0, cv::INTER_CUBIC);
  cv::Mat poster(kH, kW, CV_8U);
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u)
      poster.at<uint8_t>(v, u) =
          cv::saturate_cast<uint8_t>(160.f + 12.f * static_cast<float>(u) / kW +
                                     6.f * static_cast<float>(v) / kH + blurred.at<float>(v, u));
  poster.copyTo(a.left(cv::Rect(kLeftX, kTopY, kW, kH)));
  poster.copyTo(a.right(cv::Rect(kLeftX - kDisparity, kTopY, kW, kH)));
}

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

bool load_with_poster(AloeRig& a) {
  if (!load(a)) return false;
  paste_poster(a);
  return true;
}

struct ShakeRun {
  int frames = 0, with_objects = 0;
  int with_detections = 0;  // frames with a single-frame detection (before tracking)
  int refined = 0;          // frames whose odometry motion the image refined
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
    res.with_detections += !out.detections.empty();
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

// The same shaking rig with the untextured poster in view: the low-texture gate keeps the
// poster's noise-driven motion out of the segmentation, with odometry (refined) and with
// estimated ego-motion. Without the gate the poster is tracked as a moving object.
TEST(DepthFlowAloe, ShakingStaticRigWithAnUntexturedPosterReportsNoObject) {
  AloeRig a;
  if (!load_with_poster(a)) GTEST_SKIP() << "opencv-doc Aloe images not found in " << kDir;
  for (EgoMotion::Source source : {EgoMotion::Source::kOdometry, EgoMotion::Source::kEstimated}) {
    const ShakeRun r = run(a, source, 0.2, 3);
    const char* name = source == EgoMotion::Source::kOdometry ? "odometry" : "estimated";
    std::cout << name << " with poster: frames with a track " << r.with_objects << " of "
              << r.frames << ", with a detection " << r.with_detections << "\n";
    EXPECT_EQ(r.frames, kFrames - 1);
    EXPECT_LE(r.with_objects, r.frames / 100) << name;
  }
  DepthFlowPipeline::Params no_gate;
  no_gate.objects.min_texture_snr = 0.f;
  const ShakeRun r = run(a, EgoMotion::Source::kOdometry, 0.2, 3, no_gate);
  std::cout << "odometry with poster, no texture gate: frames with a track " << r.with_objects
            << " of " << r.frames << "\n";
  EXPECT_GT(r.with_objects, r.frames / 4);
}

}  // namespace
}  // namespace stereoflow
