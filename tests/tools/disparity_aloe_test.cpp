// Real data: Middlebury 2006 "Aloe" from Debian's opencv-doc. aloeL.jpg / aloeR.jpg are the
// full-size 1282x1110 views 1 and 5; aloeGT.png is 8-bit with the disparity in pixels at scale 1
// (measured: the median of GT / SGBM disparity over 118k pixels is 0.998; values 0..211, 0 =
// unknown). The bad-pixel rate of stereoflow's Disparity must be no worse than OpenCV's
// samples/cpp/stereo_match.cpp achieves with the same matcher and its default parameters.
#include <filesystem>
#include <iostream>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/core/disparity.hpp"
#include "daemon/tools/depth_flow_eval.hpp"

namespace stereoflow {
namespace {

const std::string kDir = STEREOFLOW_OPENCV_DATA_DIR;

struct Aloe {
  cv::Mat left_color, right_color, left, right, truth;
};

bool load(Aloe& a) {
  for (const char* f : {"aloeL.jpg", "aloeR.jpg", "aloeGT.png"})
    if (!std::filesystem::exists(kDir + "/" + f)) return false;
  a.left_color = cv::imread(kDir + "/aloeL.jpg", cv::IMREAD_COLOR);
  a.right_color = cv::imread(kDir + "/aloeR.jpg", cv::IMREAD_COLOR);
  cv::cvtColor(a.left_color, a.left, cv::COLOR_BGR2GRAY);
  cv::cvtColor(a.right_color, a.right, cv::COLOR_BGR2GRAY);
  cv::imread(kDir + "/aloeGT.png", cv::IMREAD_GRAYSCALE).convertTo(a.truth, CV_32F);
  return true;
}

// OpenCV 4.6 samples/cpp/stereo_match.cpp with its defaults: numDisparities =
// ((w/8) + 15) & -16, SGBM blockSize 3 on the colour images (cn = 3), P1 = 8 cn bs^2,
// P2 = 32 cn bs^2, preFilterCap 63, uniquenessRatio 10, speckleWindowSize 100,
// speckleRange 32, disp12MaxDiff 1, MODE_SGBM; BM blockSize 9 on gray, preFilterCap 31,
// textureThreshold 10, same uniqueness/speckle/disp12 settings.
cv::Mat sample_disparity(const Aloe& a, bool sgbm) {
  const int nd = ((a.left.cols / 8) + 15) & -16;
  cv::Mat raw;
  if (sgbm) {
    const int bs = 3, cn = 3;
    auto m = cv::StereoSGBM::create(0, nd, bs, 8 * cn * bs * bs, 32 * cn * bs * bs, 1, 63, 10, 100,
                                    32, cv::StereoSGBM::MODE_SGBM);
    m->compute(a.left_color, a.right_color, raw);
  } else {
    auto m = cv::StereoBM::create(nd, 9);
    m->setPreFilterCap(31);
    m->setTextureThreshold(10);
    m->setUniquenessRatio(10);
    m->setSpeckleWindowSize(100);
    m->setSpeckleRange(32);
    m->setDisp12MaxDiff(1);
    m->compute(a.left, a.right, raw);
  }
  cv::Mat out(raw.size(), CV_32F);
  for (int v = 0; v < raw.rows; ++v)
    for (int u = 0; u < raw.cols; ++u) {
      const int16_t r = raw.at<int16_t>(v, u);
      out.at<float>(v, u) = r > 0 ? r / 16.f : kInvalidDisparity;
    }
  return out;
}

void compare(bool sgbm) {
  Aloe a;
  if (!load(a)) GTEST_SKIP() << "opencv-doc Aloe images not found in " << kDir;
  const cv::Mat baseline = sample_disparity(a, sgbm);
  Disparity::Params p;
  p.matcher = sgbm ? Disparity::Matcher::kSGBM : Disparity::Matcher::kBM;
  p.num_disparities = 224;  // the truth reaches 211 px; the sample's 160 cannot
  p.block_size = sgbm ? 5 : 9;
  p.sgbm_mode = cv::StereoSGBM::MODE_SGBM;
  p.speckle_window_size = 100;
  Disparity disparity(p);
  cv::Mat ours;
  disparity.process(a.left, a.right, ours);
  for (double thr : {1.0, 2.0}) {
    double dens_ours = 0, dens_base = 0;
    const double bad_ours = bad_pixel_rate(ours, a.truth, thr, false, &dens_ours);
    const double bad_base = bad_pixel_rate(baseline, a.truth, thr, false, &dens_base);
    const double all_ours = bad_pixel_rate(ours, a.truth, thr, true);
    const double all_base = bad_pixel_rate(baseline, a.truth, thr, true);
    std::cout << (sgbm ? "SGBM" : "BM") << " bad>" << thr << "px  stereoflow " << bad_ours
              << " (density " << dens_ours << ", invalid counted bad " << all_ours
              << ")  opencv sample " << bad_base << " (density " << dens_base
              << ", invalid counted bad " << all_base << ")\n";
    EXPECT_LE(bad_ours, bad_base) << "threshold " << thr;
    // Not by discarding more: also with unmatched pixels counted as bad.
    EXPECT_LE(all_ours, all_base) << "threshold " << thr;
  }
}

TEST(DisparityAloe, SgbmNoWorseThanOpenCvSample) { compare(true); }
TEST(DisparityAloe, BmNoWorseThanOpenCvSample) { compare(false); }

}  // namespace
}  // namespace stereoflow
