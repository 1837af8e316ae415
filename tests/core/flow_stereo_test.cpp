// Flow stereo: analytic disparity cases, its parameters, error paths, and the accuracy
// measurement of the correlation variants that chose the defaults (docs/algorithms/flow_stereo.md).
#include "daemon/core/flow_stereo.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/triangulation.hpp"

namespace stereoflow {
namespace {

constexpr double kF = 400.0;
constexpr double kB = 0.096;

// An ideal rig: rectification is the identity, so bands drawn in "rectified" images have a
// known disparity. T.x < 0: the right camera sits at +x of the left one (the usual layout).
StereoCalibration ideal_calibration(cv::Size size = {640, 480}, double tx = -kB) {
  StereoCalibration c;
  c.image_size = size;
  c.K1 = cv::Matx33d(kF, 0, 319.5, 0, kF, 239.5, 0, 0, 1);
  c.K2 = c.K1;
  c.T = cv::Vec3d(tx, 0, 0);
  return c;
}

// Horizontal coverage of the band [c - w/2, c + w/2] by pixel u (pixels are [u-0.5, u+0.5]).
double coverage(int u, double lo, double hi) {
  return std::max(0.0, std::min(u + 0.5, hi) - std::max(u - 0.5, lo));
}

// Draws an anti-aliased vertical band (value 255 * coverage) on rows [v0, v1).
void draw_band(cv::Mat& img, double centre, double width, int v0 = 0, int v1 = -1) {
  if (v1 < 0) v1 = img.rows;
  for (int v = v0; v < v1; ++v)
    for (int u = 0; u < img.cols; ++u) {
      const double c = coverage(u, centre - width / 2, centre + width / 2);
      if (c > 0)
        img.at<uint8_t>(v, u) = cv::saturate_cast<uint8_t>(img.at<uint8_t>(v, u) + 255 * c);
    }
}

// Pixels [first, first + width) of rows [v0, v1) set to 255.
void fill_band(cv::Mat& img, int first, int width, int v0 = 0, int v1 = -1) {
  if (v1 < 0) v1 = img.rows;
  img(cv::Rect(first, v0, width, v1 - v0)).setTo(255);
}

FlowImage flow_image(cv::Size size) {
  FlowImage f;
  f.flow = cv::Mat::zeros(size, CV_8UC1);
  return f;
}

FlowStereo::Params paper_params() {
  FlowStereo::Params p;
  p.sum_block_rows = false;
  p.subpixel = false;
  p.correlation = FlowStereo::Correlation::kBinary;
  p.points_all_block_rows = false;
  p.points_at_run_centres = false;
  p.roi_whole_runs = false;
  return p;
}

TEST(FlowStereo, DisparityRangeComesFromTheWorkingDepthRange) {
  const Rectifier rect(ideal_calibration());
  FlowStereo fs(rect, FlowStereo::Params{});
  const double fb = rect.focal_px() * rect.baseline_m();
  EXPECT_EQ(fs.d_min_px(), static_cast<int>(std::floor(fb / 1.5)));
  EXPECT_EQ(fs.d_max_px(), static_cast<int>(std::ceil(fb / 0.15)));
  EXPECT_GE(fs.d_min_px(), 1);
  FlowStereo::Params p;
  p.d_min_px = 5;
  p.d_max_px = 60;
  fs.set_params(p);
  EXPECT_EQ(fs.d_min_px(), 5);
  EXPECT_EQ(fs.d_max_px(), 60);
}

// A band of width 20 at disparity 40 in every row: every block finds d* = 40 exactly, and the
// matching points are the band's pixels, in every variant.
TEST(FlowStereo, KnownDisparityBandGivesThatDisparity) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 300, 20);
  fill_band(R.flow, 260, 20);
  for (int variant = 0; variant < 4; ++variant) {
    FlowStereo::Params p = paper_params();
    p.correlation =
        variant & 1 ? FlowStereo::Correlation::kMinWeighted : FlowStereo::Correlation::kBinary;
    p.subpixel = (variant & 2) != 0;
    p.sum_block_rows = (variant & 2) != 0;
    FlowStereo fs(rect, p);
    StereoMatches m;
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    SCOPED_TRACE("variant " + std::to_string(variant));
    ASSERT_EQ(fs.matched_blocks(), 48);  // 480 rows / 10, the last block included
    for (float d : fs.block_disparity()) EXPECT_NEAR(d, 40.0f, 1e-4);
    ASSERT_EQ(m.size(), 48u * 20u);
    for (const StereoMatch& s : m) {
      EXPECT_GE(s.u, 300.f);
      EXPECT_LT(s.u, 320.f);
      EXPECT_NEAR(s.disparity, 40.f, 1e-4);
      EXPECT_EQ(static_cast<int>(s.v) % 10, 4);  // the block's middle row
    }
  }
}

// Bands of different widths: the binary correlation is a trapezoid with a plateau of
// |w_L - w_R| + 1 maxima. The plateau centre aligns the band centres; kFirst takes the far end.
TEST(FlowStereo, TiesResolveToThePlateauCentre) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 295, 30);  // pixels 295..324
  fill_band(R.flow, 250, 20);  // pixels 250..269 -> every d in [45, 55] overlaps 20
  FlowStereo::Params p = paper_params();
  FlowStereo fs(rect, p);
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_GT(fs.matched_blocks(), 0);
  EXPECT_FLOAT_EQ(fs.block_disparity()[10], 50.f);
  p.tie_break = FlowStereo::TieBreak::kFirst;
  fs.set_params(p);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_FLOAT_EQ(fs.block_disparity()[10], 45.f);
}

// A band that overlaps only 10 pixels per row fails the paper's single-row test (16) but
// passes when the block's 10 rows are summed.
TEST(FlowStereo, MatchThresholdAndBlockSum) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 295, 10);
  fill_band(R.flow, 235, 10);
  FlowStereo::Params p = paper_params();
  FlowStereo fs(rect, p);
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(fs.matched_blocks(), 0);
  EXPECT_TRUE(m.empty());
  p.sum_block_rows = true;
  fs.set_params(p);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(fs.matched_blocks(), 48);
  EXPECT_FLOAT_EQ(fs.block_disparity()[0], 60.f);
  EXPECT_EQ(m.size(), 48u * 10u);
  p.points_all_block_rows = true;
  fs.set_params(p);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(m.size(), 480u * 10u);
}

// With points_at_run_centres a row gives one point per run of matching pixels, at the run's
// centre: two bands of 10 and 5 pixels give two points per row, at u = 299.5 and 352.
TEST(FlowStereo, RunCentresGiveOnePointPerRunAtItsCentre) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 295, 10);
  fill_band(R.flow, 235, 10);
  fill_band(L.flow, 350, 5);
  fill_band(R.flow, 290, 5);
  FlowStereo::Params p = paper_params();
  p.sum_block_rows = true;
  p.points_all_block_rows = true;
  FlowStereo fs(rect, p);
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_EQ(m.size(), 480u * 15u) << "one point per matching pixel without run centres";
  p.points_at_run_centres = true;
  fs.set_params(p);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_EQ(m.size(), 480u * 2u);
  for (size_t i = 0; i < m.size(); i += 2) {
    EXPECT_FLOAT_EQ(m[i].u, 299.5f);
    EXPECT_FLOAT_EQ(m[i + 1].u, 352.f);
    EXPECT_FLOAT_EQ(m[i].v, m[i + 1].v);
    EXPECT_FLOAT_EQ(m[i].disparity, 60.f);
  }
}

// The true match lies outside the disparity range: it must not be found, and d = 0 (which the
// original code allowed) is never produced.
TEST(FlowStereo, DisparityOutsideTheRangeIsNotMatched) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 290, 20);
  fill_band(R.flow, 290, 20);  // d = 0: a point at infinity
  FlowStereo fs(rect, paper_params());
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(fs.matched_blocks(), 0);
  FlowStereo::Params p = paper_params();
  p.d_min_px = 10;
  p.d_max_px = 30;
  fs.set_params(p);
  L.flow.setTo(0);
  R.flow.setTo(0);
  fill_band(L.flow, 290, 20);
  fill_band(R.flow, 240, 20);  // d = 50 > d_max
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  for (float d : fs.block_disparity()) {
    if (!std::isnan(d)) {
      EXPECT_LE(d, 30.f);
    }
  }
}

// An image height that is not a multiple of the row step: the last, short block is processed
// with its own disparity (the original kept a stale 0 there).
TEST(FlowStereo, LastShortBlockGetsItsOwnDisparity) {
  const Rectifier rect(ideal_calibration({640, 485}));
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 290, 20, 0, 480);
  fill_band(R.flow, 250, 20, 0, 480);
  fill_band(L.flow, 390, 20, 480, 485);
  fill_band(R.flow, 320, 20, 480, 485);
  FlowStereo fs(rect, paper_params());
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_EQ(fs.block_disparity().size(), 49u);
  EXPECT_FLOAT_EQ(fs.block_disparity()[47], 40.f);
  EXPECT_FLOAT_EQ(fs.block_disparity()[48], 70.f);
  int last = 0;
  for (const StereoMatch& s : m)
    if (s.v >= 480) {
      ++last;
      EXPECT_EQ(s.v, 482.f);
      EXPECT_FLOAT_EQ(s.disparity, 70.f);
    }
  EXPECT_EQ(last, 20);
}

// The exist threshold (0.08 of 255 = 20.4): a faint right band correlates (> 0) but does not
// produce matching points.
TEST(FlowStereo, ExistThresholdGatesTheMatchingPoints) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 290, 20);
  R.flow(cv::Rect(250, 0, 10, 480)).setTo(255);
  R.flow(cv::Rect(260, 0, 10, 480)).setTo(20);  // above 0, not above 0.08
  FlowStereo fs(rect, paper_params());
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_EQ(fs.matched_blocks(), 48);
  EXPECT_FLOAT_EQ(fs.block_disparity()[0], 40.f);
  EXPECT_EQ(m.size(), 48u * 10u);
  for (const StereoMatch& s : m) EXPECT_LT(s.u, 300.f);
}

TEST(FlowStereo, RoiMasksRestrictTheSearch) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 290, 20);
  fill_band(R.flow, 250, 20);
  fill_band(L.flow, 490, 20);  // a distractor that would win where it overlaps more
  fill_band(R.flow, 425, 30);
  cv::Mat roiL = cv::Mat::zeros(rect.size(), CV_8UC1), roiR = cv::Mat::zeros(rect.size(), CV_8UC1);
  roiL(cv::Rect(250, 0, 100, 480)).setTo(255);
  roiR(cv::Rect(200, 0, 100, 480)).setTo(255);
  FlowStereo fs(rect, paper_params());
  StereoMatches m;
  fs.process(L, R, roiL, roiR, m);
  ASSERT_EQ(fs.matched_blocks(), 48);
  for (float d : fs.block_disparity()) EXPECT_FLOAT_EQ(d, 40.f);
  for (const StereoMatch& s : m) EXPECT_LT(s.u, 350.f);
  // Outside the ROI of the top half nothing is matched.
  roiL(cv::Rect(0, 0, 640, 240)).setTo(0);
  fs.process(L, R, roiL, roiR, m);
  EXPECT_EQ(fs.matched_blocks(), 24);
  for (const StereoMatch& s : m) EXPECT_GE(s.v, 240.f);
}

// A stream that reaches beyond the image ROI's edge (a stream whipping out of the planner's
// upright cone): with roi_whole_runs its run is taken whole, so the run-centre point is on the
// stream's axis; without, the run is cut at the edge and the point lies between the axis and
// the edge. d* is found inside the ROIs either way. Second case: a run across a 64-pixel word.
TEST(FlowStereo, RoiWholeRunsKeepsARunThatCrossesTheRoiEdge) {
  const Rectifier rect(ideal_calibration());
  struct Case {
    int band, width, roi_end;  // left band [band, band + width), left ROI [0, roi_end)
  };
  for (const Case c : {Case{290, 20, 300}, Case{100, 60, 110}}) {
    FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
    fill_band(L.flow, c.band, c.width);
    fill_band(R.flow, c.band - 40, c.width);
    fill_band(L.flow, 500, 10);  // motion that does not touch the ROI stays out
    fill_band(R.flow, 460, 10);
    cv::Mat roiL = cv::Mat::zeros(rect.size(), CV_8UC1),
            roiR = cv::Mat::zeros(rect.size(), CV_8UC1);
    roiL(cv::Rect(0, 0, c.roi_end, 480)).setTo(255);
    roiR(cv::Rect(0, 0, c.roi_end - 40, 480)).setTo(255);
    FlowStereo::Params p = paper_params();
    p.sum_block_rows = true;
    p.points_all_block_rows = true;
    p.points_at_run_centres = true;
    p.roi_whole_runs = false;
    FlowStereo fs(rect, p);
    StereoMatches m;
    fs.process(L, R, roiL, roiR, m);
    ASSERT_EQ(fs.matched_blocks(), 48);
    for (float d : fs.block_disparity()) EXPECT_FLOAT_EQ(d, 40.f);
    ASSERT_EQ(m.size(), 480u);
    const float cut = 0.5f * static_cast<float>(c.band + c.roi_end - 1);
    const float axis = 0.5f * static_cast<float>(c.band + c.band + c.width - 1);
    for (const StereoMatch& s : m) EXPECT_FLOAT_EQ(s.u, cut) << "cut at the ROI's edge";
    p.roi_whole_runs = true;
    fs.set_params(p);
    fs.process(L, R, roiL, roiR, m);
    for (float d : fs.block_disparity()) EXPECT_FLOAT_EQ(d, 40.f);
    ASSERT_EQ(m.size(), 480u);
    for (const StereoMatch& s : m) {
      EXPECT_FLOAT_EQ(s.u, axis) << "the whole run";
      EXPECT_FLOAT_EQ(s.disparity, 40.f);
    }
  }
}

// d* is found on the smeared (OR'd) flow images, the points come from this frame's motion.
TEST(FlowStereo, PositionsFromRecentAvoidTheTemporalSmear) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 280, 40);
  fill_band(R.flow, 240, 40);
  L.recent = cv::Mat::zeros(rect.size(), CV_8UC1);
  R.recent = cv::Mat::zeros(rect.size(), CV_8UC1);
  L.recent(cv::Rect(305, 0, 6, 480)).setTo(255);
  R.recent(cv::Rect(267, 0, 6, 480)).setTo(255);  // pairs with left u = 307..312
  FlowStereo::Params p = paper_params();
  p.positions_from_recent = true;
  p.recent_both = true;
  FlowStereo fs(rect, p);
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_EQ(m.size(), 48u * 4u);  // recent in both: u = 307..310
  for (const StereoMatch& s : m) {
    EXPECT_GE(s.u, 307.f);
    EXPECT_LE(s.u, 310.f);
    EXPECT_FLOAT_EQ(s.disparity, 40.f);
  }
  // Left recent only (the default): the right side only has to exist in the flow image.
  p.recent_both = false;
  fs.set_params(p);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_EQ(m.size(), 48u * 6u);
  for (const StereoMatch& s : m) {
    EXPECT_GE(s.u, 305.f);
    EXPECT_LE(s.u, 310.f);
  }
  // A block without motion in `recent` falls back to the flow images' points, unless told not to.
  L.recent(cv::Rect(0, 0, 640, 100)).setTo(0);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(m.size(), 10u * 40u + 38u * 6u);
  p.recent_fallback = false;
  fs.set_params(p);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(m.size(), 38u * 6u);
  // Motion marked vacated (it shows the background now: a blob has just left) gives no point
  // and no fallback: the first block (its sample row 4) loses its 40 fallback points.
  p.recent_fallback = true;
  fs.set_params(p);
  L.recent(cv::Rect(305, 0, 6, 10)).setTo(kVacatedMotion);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(m.size(), 9u * 40u + 38u * 6u);
  for (const StereoMatch& s : m) EXPECT_GE(s.v, 10.f);
  // Without `recent` the flow images are used.
  L.recent.release();
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(m.size(), 48u * 40u);
}

// Sub-pixel: a band at a fractional disparity, anti-aliased as the rectification remap leaves
// it, is recovered to a small fraction of a pixel by the weighted correlation.
TEST(FlowStereo, SubpixelDisparityOfAnAntialiasedBand) {
  const Rectifier rect(ideal_calibration());
  for (double d_true : {40.0, 40.25, 40.5, 40.8, 71.37}) {
    FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
    draw_band(L.flow, 300.3, 12);
    draw_band(R.flow, 300.3 - d_true, 12);
    FlowStereo::Params p;  // defaults
    FlowStereo fs(rect, p);
    StereoMatches m;
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    ASSERT_EQ(fs.matched_blocks(), 48);
    EXPECT_NEAR(fs.block_disparity()[20], d_true, 0.1) << d_true;
    p.subpixel = false;
    fs.set_params(p);
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    EXPECT_NEAR(fs.block_disparity()[20], d_true, 0.5 + 1e-6) << d_true;
    EXPECT_FLOAT_EQ(fs.block_disparity()[20], std::round(fs.block_disparity()[20]));
  }
}

// Gray frame: a background of vertical stripes (an outline-free texture would do too) with a
// dark stream of the given width, its edges anti-aliased at sub-pixel positions.
cv::Mat gray_with_stream(cv::Size size, double centre, double width) {
  cv::Mat g(size, CV_8UC1);
  for (int v = 0; v < size.height; ++v)
    for (int u = 0; u < size.width; ++u) {
      const double bg = 150 + 12 * std::sin(0.05 * u + 0.11 * v);
      const double c = coverage(u, centre - width / 2, centre + width / 2);
      g.at<uint8_t>(v, u) = cv::saturate_cast<uint8_t>(bg * (1 - c) + 40 * c);
    }
  return g;
}

// edge_refine: the flow images are masks on the pixel grid (a vertical stream's mask edges are
// whole pixels, so d* is quantized), the gray frames have the stream's outline at its true
// sub-pixel position. The refined run disparities recover it within 0.05 px; the flow images
// alone are off by the fraction.
TEST(FlowStereo, EdgeRefineRecoversSubpixelDisparityFromTheGrayOutline) {
  const Rectifier rect(ideal_calibration());
  for (double d_true : {40.3, 40.45, 40.7, 57.62}) {
    const double cl = 300.2, cr = cl - d_true, w = 5.0;
    FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
    // The masks as the detector leaves them: the pixels whose centre is inside the stream.
    const int l0 = static_cast<int>(std::ceil(cl - w / 2 - 0.5)),
              l1 = static_cast<int>(std::floor(cl + w / 2 - 0.5));
    const int r0 = static_cast<int>(std::ceil(cr - w / 2 - 0.5)),
              r1 = static_cast<int>(std::floor(cr + w / 2 - 0.5));
    fill_band(L.flow, l0, l1 - l0 + 1);
    fill_band(R.flow, r0, r1 - r0 + 1);
    L.gray = gray_with_stream(rect.size(), cl, w);
    R.gray = gray_with_stream(rect.size(), cr, w);
    SCOPED_TRACE("d_true " + std::to_string(d_true));
    FlowStereo::Params p;  // defaults: edge_refine on
    ASSERT_TRUE(p.edge_refine);
    FlowStereo fs(rect, p);
    StereoMatches m;
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    ASSERT_EQ(m.size(), 480u);  // one run per row
    for (const StereoMatch& s : m) EXPECT_NEAR(s.disparity, d_true, 0.05);
    // Without the gray frames, or with the refinement off: the flow images' quantized d*.
    p.edge_refine = false;
    fs.set_params(p);
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    ASSERT_EQ(m.size(), 480u);
    const double old_err = std::abs(m[240].disparity - d_true);
    EXPECT_GT(old_err, 0.25);
    EXPECT_NEAR(m[240].disparity, static_cast<float>(l0 - r0), 1e-4);
  }
}

// skew_compensation: the cameras are not synchronized. A thin stream (3 px) moving sideways at
// 240 px/s is seen by the right camera 8 ms after the left one, 1.92 px further on, so the
// outline disparity reads 1.92 px too small (about 2.4 cm at 0.4 m on this rig). With the
// right camera's previous frame (16.7 ms earlier) the right edges are brought back to the left
// capture time: within 0.05 px of the true disparity. Also when the right frame is the earlier
// one (extrapolated by 4 ms), and without the previous frame the uncompensated error remains.
TEST(FlowStereo, SkewCompensationBringsAMovingStreamToTheLeftCaptureTime) {
  const Rectifier rect(ideal_calibration());
  constexpr double kV = 240.0, kD = 57.3, kW = 3.0, kPeriod = 1.0 / 60;
  for (double skew : {0.008, -0.004}) {
    SCOPED_TRACE("skew " + std::to_string(skew));
    const int64_t t_left = 1'000'000'000,
                  t_right = t_left + static_cast<int64_t>(std::llround(skew * 1e9));
    const double cl = 300.4;                   // at t_left
    const double cr = cl - kD + kV * skew;     // the right camera's view at t_right
    const double cr_prev = cr - kV * kPeriod;  // and one frame before
    FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
    fill_band(L.flow, static_cast<int>(std::lround(cl - 2)), 5);
    fill_band(R.flow, static_cast<int>(std::lround(cr - 2)), 5);
    L.gray = gray_with_stream(rect.size(), cl, kW);
    R.gray = gray_with_stream(rect.size(), cr, kW);
    L.t_ns = t_left;
    R.t_ns = t_right;
    FlowStereo::Params p;  // edge_refine on by default
    p.skew_compensation = true;
    FlowStereo fs(rect, p);
    StereoMatches m;
    // Without the previous frame: the disparity at the two capture times.
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    ASSERT_EQ(m.size(), 480u);
    EXPECT_NEAR(m[240].disparity, kD - kV * skew, 0.05);
    R.prev_gray = gray_with_stream(rect.size(), cr_prev, kW);
    R.prev_t_ns = t_right - static_cast<int64_t>(std::llround(kPeriod * 1e9));
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    ASSERT_EQ(m.size(), 480u);
    for (const StereoMatch& s : m) EXPECT_NEAR(s.disparity, kD, 0.05);
    // A previous frame too old to stand for the motion is not used.
    R.prev_t_ns = t_right - FlowStereo::kSkewMaxIntervalNs - 1;
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    EXPECT_NEAR(m[240].disparity, kD - kV * skew, 0.05);
    // Off: as seen.
    R.prev_t_ns = t_right - static_cast<int64_t>(std::llround(kPeriod * 1e9));
    p.skew_compensation = false;
    fs.set_params(p);
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    EXPECT_NEAR(m[240].disparity, kD - kV * skew, 0.05);
  }
}

// edge_refine needs the outline in both gray frames; where it is not there (a flat right frame,
// a stream of too little contrast), a run keeps d* (kBlockDisparity), takes the median of its
// block's refined runs (kBlockMedian) or is dropped (kDrop).
TEST(FlowStereo, EdgeRefineWithoutAnOutlineKeepsOrDropsTheRun) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 298, 5);
  fill_band(R.flow, 258, 5);
  L.gray = gray_with_stream(rect.size(), 300.2, 5.0);
  R.gray = gray_with_stream(rect.size(), 300.2 - 40.4, 5.0);
  // Rows 0..4 of the right frame lose the stream: the first block is half refined.
  cv::Mat flat = gray_with_stream(rect.size(), -100, 5.0);
  flat.rowRange(0, 5).copyTo(R.gray.rowRange(0, 5));
  FlowStereo::Params p;
  StereoMatches m;
  {
    FlowStereo fs(rect, p);
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    ASSERT_EQ(m.size(), 480u);
    // Rows 0..3 have no outline in the right frame (row 4's 3-row gradient still sees row 5's).
    for (int v = 0; v < 4; ++v) EXPECT_FLOAT_EQ(m[v].disparity, 40.f) << v;
    for (int v = 6; v < 480; ++v) EXPECT_NEAR(m[v].disparity, 40.4, 0.05) << v;
  }
  {
    p.edge_unmatched = FlowStereo::EdgeUnmatched::kBlockMedian;
    FlowStereo fs(rect, p);
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    ASSERT_EQ(m.size(), 480u);
    for (const StereoMatch& s : m) EXPECT_NEAR(s.disparity, 40.4, 0.05) << s.v;
  }
  {
    p.edge_unmatched = FlowStereo::EdgeUnmatched::kDrop;
    FlowStereo fs(rect, p);
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    ASSERT_GE(m.size(), 474u);
    ASSERT_LE(m.size(), 476u);
    EXPECT_GE(m.front().v, 4.f);
  }
  // A right frame without the stream at all: nothing to refine, every run keeps d*.
  R.gray = flat;
  p.edge_unmatched = FlowStereo::EdgeUnmatched::kBlockDisparity;
  FlowStereo fs(rect, p);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_EQ(m.size(), 480u);
  for (const StereoMatch& s : m) EXPECT_FLOAT_EQ(s.disparity, 40.f);
}

// kDropIsolated: a stretch of runs with no outline (motion-cue residue where the stream no
// longer is: the mask of a falling blob's trail) is dropped when no refined run lies within
// edge_support_rows rows; unrefined runs next to refined ones stay, at d*.
TEST(FlowStereo, EdgeRefineDropIsolatedRemovesLongStretchesWithoutAnOutline) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 298, 5);
  fill_band(R.flow, 258, 5);
  // The stream is in the gray frames on rows 100..199 only; elsewhere only its mask remains.
  const cv::Mat bg = gray_with_stream(rect.size(), -100, 5.0);
  L.gray = bg.clone();
  R.gray = bg.clone();
  gray_with_stream(rect.size(), 300.2, 5.0).rowRange(100, 200).copyTo(L.gray.rowRange(100, 200));
  gray_with_stream(rect.size(), 259.8, 5.0).rowRange(100, 200).copyTo(R.gray.rowRange(100, 200));
  FlowStereo::Params p;
  p.edge_unmatched = FlowStereo::EdgeUnmatched::kDropIsolated;
  p.edge_support_rows = 10;
  FlowStereo fs(rect, p);
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_FALSE(m.empty());
  // Refined rows 100..199 (their 3-row gradients reach one row beyond), plus 10 rows each side.
  EXPECT_GE(m.front().v, 88.f);
  EXPECT_LE(m.front().v, 90.f);
  EXPECT_GE(m.back().v, 209.f);
  EXPECT_LE(m.back().v, 211.f);
  for (const StereoMatch& s : m) {
    if (s.v >= 101 && s.v <= 198) {
      EXPECT_NEAR(s.disparity, 40.4, 0.05) << s.v;
    }
    if (s.v < 98 || s.v > 201) {
      EXPECT_FLOAT_EQ(s.disparity, 40.f) << s.v;
    }
  }
  // Without the option every row keeps its point.
  p.edge_unmatched = FlowStereo::EdgeUnmatched::kBlockDisparity;
  fs.set_params(p);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_EQ(m.size(), 480u);
}

// A rig listed with the right camera on the -x side: points in front have u_left < u_right,
// i.e. negative disparity. Flow stereo searches the mirrored shift and triangulation still
// puts the point in front.
TEST(FlowStereo, MirroredRigGivesNegativeDisparityInFront) {
  const Rectifier rect(ideal_calibration({640, 480}, +kB));
  ASSERT_GT(rect.P2()(0, 3), 0);
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  fill_band(L.flow, 290, 20);
  fill_band(R.flow, 330, 20);
  FlowStereo fs(rect, paper_params());
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  ASSERT_EQ(fs.matched_blocks(), 48);
  EXPECT_FLOAT_EQ(fs.block_disparity()[3], -40.f);
  ASSERT_EQ(m.size(), 48u * 20u);
  for (const StereoMatch& s : m) EXPECT_GE(s.u, 290.f);
  std::vector<cv::Point3f> pts;
  Triangulator(rect).process(m, cv::Matx44d::eye(), pts);
  ASSERT_EQ(pts.size(), m.size());
  EXPECT_NEAR(pts[0].z, rect.focal_px() * std::abs(rect.baseline_m()) / 40.0, 1e-3);
}

TEST(FlowStereo, BadInputIsAnInputError) {
  const Rectifier rect(ideal_calibration());
  FlowStereo fs(rect, FlowStereo::Params{});
  FlowImage L = flow_image(rect.size()), R = flow_image({320, 240});
  StereoMatches m;
  EXPECT_THROW(fs.process(L, R, cv::Mat(), cv::Mat(), m), InputError);
  R = flow_image(rect.size());
  EXPECT_THROW(fs.process(L, R, cv::Mat::zeros(10, 10, CV_8UC1), cv::Mat(), m), InputError);
  L.flow = cv::Mat::zeros(rect.size(), CV_32FC1);
  EXPECT_THROW(fs.process(L, R, cv::Mat(), cv::Mat(), m), InputError);
  FlowStereo::Params p;
  p.row_step = 0;
  EXPECT_THROW(fs.set_params(p), InputError);
  EXPECT_EQ(fs.params().row_step, 10);  // the old parameters stay
  p = FlowStereo::Params{};
  p.min_depth_m = 2.0;
  EXPECT_THROW(FlowStereo(rect, p), InputError);
  p = FlowStereo::Params{};
  p.d_min_px = 100;
  p.d_max_px = 50;
  try {
    FlowStereo bad(rect, p);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "flow_stereo.d_min_px");
  }
}

TEST(FlowStereo, OutputIsReservedOnceAndReused) {
  const Rectifier rect(ideal_calibration());
  FlowImage L = flow_image(rect.size()), R = flow_image(rect.size());
  FlowStereo fs(rect, FlowStereo::Params{});
  StereoMatches m;
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  const StereoMatch* data = m.data();
  const size_t cap = m.capacity();
  // Everything matches: the most points a frame can produce.
  L.flow.setTo(255);
  R.flow.setTo(255);
  fs.process(L, R, cv::Mat(), cv::Mat(), m);
  EXPECT_GT(m.size(), 0u);
  EXPECT_EQ(m.data(), data);
  EXPECT_EQ(m.capacity(), cap);
}

// ---------------------------------------------------------------------------------------------
// Accuracy of the correlation variants on synthetic streams with known disparity.
//
// Each camera's flow image is made the way the flow detector makes it: a binary stream mask
// whose edges differ between the cameras (independent +-2 px jitter held over 4..16 rows, as
// morphology on unsynchronized frames leaves them), random gaps (jelly, droplets), a few
// spurious blobs, rendered with the sub-pixel edge coverage the rectification remap leaves,
// then the paper's vertical 1x20 mean (step E). The stream is 2..24 px wide, slanted and
// wavy, at a disparity that varies linearly with the row (a stream not parallel to the image
// plane). Reported: blocks matched (of blocks whose sample row holds the stream in both
// images), share of them within +-1 px, and the mean / p90 absolute error of those.
struct Scene {
  cv::Mat L, R;
  std::vector<double> d_true;  // per row
  std::vector<uint8_t> present;
};

Scene make_scene(std::mt19937& rng, cv::Size size, bool noisy) {
  std::uniform_real_distribution<double> U(0, 1);
  Scene s;
  s.d_true.resize(size.height);
  s.present.assign(size.height, 0);
  const double width = 2 + 22 * U(rng);
  const double d0 = 30 + 150 * U(rng), dd = (U(rng) - 0.5) * 30;
  const double u0 = 200 + 250 * U(rng), slope = (U(rng) - 0.5) * 0.6;
  const double amp = 8 * U(rng), period = 60 + 200 * U(rng);
  cv::Mat binL(size, CV_32F, 0.f), binR(size, CV_32F, 0.f);
  for (int cam = 0; cam < 2; ++cam) {
    cv::Mat& img = cam == 0 ? binL : binR;
    double jl = 0, jr = 0;
    int hold = 0, gap = 0;
    for (int v = 0; v < size.height; ++v) {
      const double d = d0 + dd * (v - size.height / 2) / size.height;
      const double c = u0 + slope * (v - size.height / 2) + amp * std::sin(v / period * 2 * CV_PI) -
                       (cam == 1 ? d : 0.0);
      if (cam == 0) s.d_true[v] = d;
      if (hold-- <= 0) {
        hold = 4 + static_cast<int>(12 * U(rng));
        jl = noisy ? std::round((U(rng) - 0.5) * 2) : 0.0;
        jr = noisy ? std::round((U(rng) - 0.5) * 2) : 0.0;
        if (noisy && U(rng) < 0.06) gap = 5 + static_cast<int>(20 * U(rng));
      }
      if (gap > 0) {
        --gap;
        continue;
      }
      double lo = c - width / 2 + jl, hi = c + width / 2 + jr;
      if (hi - lo < 1) hi = lo + 1;
      for (int u = std::max(0, static_cast<int>(lo) - 1);
           u < std::min(size.width, static_cast<int>(hi) + 2); ++u)
        img.at<float>(v, u) = static_cast<float>(coverage(u, lo, hi));
    }
    // Spurious blobs that the other camera does not see.
    const int blobs = noisy ? static_cast<int>(3 * U(rng)) : 0;
    for (int b = 0; b < blobs; ++b) {
      const cv::Point c(static_cast<int>(U(rng) * size.width),
                        static_cast<int>(U(rng) * size.height));
      cv::circle(img, c, 3 + static_cast<int>(8 * U(rng)), cv::Scalar(1.0), cv::FILLED);
    }
  }
  for (int v = 0; v < size.height; ++v)
    s.present[v] = cv::countNonZero(binL.row(v)) > 0 && cv::countNonZero(binR.row(v)) > 0;
  cv::Mat fl, fr;
  cv::blur(binL, fl, {1, 20}, {-1, -1}, cv::BORDER_CONSTANT);
  cv::blur(binR, fr, {1, 20}, {-1, -1}, cv::BORDER_CONSTANT);
  fl.convertTo(s.L, CV_8U, 255.0);
  fr.convertTo(s.R, CV_8U, 255.0);
  return s;
}

struct Score {
  int blocks = 0, matched = 0, within = 0;
  std::vector<double> err;  // |d* - d| of the blocks within +-1 px
  double within_pct() const { return matched ? 100.0 * within / matched : 0; }
  double matched_pct() const { return blocks ? 100.0 * matched / blocks : 0; }
  double mean_err() const {
    double s = 0;
    for (double e : err) s += e;
    return err.empty() ? 0 : s / err.size();
  }
  double p90_err() const {
    if (err.empty()) return 0;
    std::vector<double> e = err;
    std::nth_element(e.begin(), e.begin() + e.size() * 9 / 10, e.end());
    return e[e.size() * 9 / 10];
  }
};

Score measure(const Rectifier& rect, const FlowStereo::Params& p, int scenes, unsigned seed,
              bool noisy) {
  std::mt19937 rng(seed);
  FlowStereo fs(rect, p);
  StereoMatches m;
  Score sc;
  for (int i = 0; i < scenes; ++i) {
    Scene s = make_scene(rng, rect.size(), noisy);
    FlowImage L, R;
    L.flow = s.L;
    R.flow = s.R;
    fs.process(L, R, cv::Mat(), cv::Mat(), m);
    for (size_t b = 0; b < fs.block_disparity().size(); ++b) {
      const int vs = static_cast<int>(b) * p.row_step + (p.row_step - 1) / 2;
      if (!s.present[vs]) continue;
      ++sc.blocks;
      const float d = fs.block_disparity()[b];
      if (std::isnan(d)) continue;
      ++sc.matched;
      const double e = std::abs(d - s.d_true[vs]);
      if (e <= 1.0) {
        ++sc.within;
        sc.err.push_back(e);
      }
    }
  }
  return sc;
}

TEST(FlowStereoAccuracy, VariantsOnSyntheticStreams) {
  const Rectifier rect(ideal_calibration());
  using C = FlowStereo::Correlation;
  using S = FlowStereo::SubpixelFit;
  struct Variant {
    const char* name;
    C corr;
    bool sum;
    bool sub;
    S fit;
  };
  const Variant variants[] = {
      {"binary, one row (paper)", C::kBinary, false, false, S::kEquiangular},
      {"binary, one row, parabola", C::kBinary, false, true, S::kParabola},
      {"binary, one row, equiangular", C::kBinary, false, true, S::kEquiangular},
      {"binary, block sum", C::kBinary, true, false, S::kEquiangular},
      {"binary, block sum, parabola", C::kBinary, true, true, S::kParabola},
      {"binary, block sum, equiangular", C::kBinary, true, true, S::kEquiangular},
      {"min-weighted, one row", C::kMinWeighted, false, false, S::kEquiangular},
      {"min-weighted, one row, parabola", C::kMinWeighted, false, true, S::kParabola},
      {"min-weighted, one row, equiangular", C::kMinWeighted, false, true, S::kEquiangular},
      {"min-weighted, block sum", C::kMinWeighted, true, false, S::kEquiangular},
      {"min-weighted, block sum, parabola", C::kMinWeighted, true, true, S::kParabola},
      {"min-weighted, block sum, equiangular", C::kMinWeighted, true, true, S::kEquiangular},
  };
  constexpr int kScenes = 40;
  constexpr unsigned kSeed = 2016;
  for (bool noisy : {false, true}) {
    std::printf("\n%s scenes (%d, seed %u)\n", noisy ? "noisy" : "clean", kScenes, kSeed);
    std::printf(
        "| variant | blocks matched %% | within +-1 px %% | mean abs err px | p90 abs err px |\n");
    std::printf("|---|---|---|---|---|\n");
    Score paper;
    for (const Variant& v : variants) {
      FlowStereo::Params p;
      p.correlation = v.corr;
      p.sum_block_rows = v.sum;
      p.subpixel = v.sub;
      p.subpixel_fit = v.fit;
      const Score sc = measure(rect, p, kScenes, kSeed, noisy);
      std::printf("| %s | %.1f | %.1f | %.3f | %.3f |\n", v.name, sc.matched_pct(), sc.within_pct(),
                  sc.mean_err(), sc.p90_err());
      if (&v == &variants[0]) paper = sc;
    }
    const Score def = measure(rect, FlowStereo::Params{}, kScenes, kSeed, noisy);
    std::printf("| **defaults** | %.1f | %.1f | %.3f | %.3f |\n", def.matched_pct(),
                def.within_pct(), def.mean_err(), def.p90_err());
    // The defaults must beat the paper's variant: more blocks matched, more of them right, and
    // a smaller error.
    SCOPED_TRACE(noisy ? "noisy" : "clean");
    EXPECT_GT(def.blocks, 500);
    EXPECT_GE(def.matched_pct(), paper.matched_pct());
    EXPECT_GE(def.within_pct(), paper.within_pct());
    EXPECT_LT(def.mean_err(), paper.mean_err());
    EXPECT_GE(def.within_pct(), noisy ? 90.0 : 99.0);
  }
}

}  // namespace
}  // namespace stereoflow
