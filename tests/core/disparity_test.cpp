#include "daemon/core/disparity.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>

#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

cv::Mat texture(cv::Size size, int seed) {
  cv::Mat noise(size, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 1.2);
  cv::normalize(noise, noise, 0, 255, cv::NORM_MINMAX);
  return noise;
}

// right(u) = left(u + d): a fronto-parallel plane at disparity d.
cv::Mat shift_left(const cv::Mat& img, double d) {
  cv::Mat out;
  const cv::Matx23d M(1, 0, -d, 0, 1, 0);
  cv::warpAffine(img, out, M, img.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  return out;
}

class DisparityMatchers : public ::testing::TestWithParam<Disparity::Matcher> {};

TEST_P(DisparityMatchers, RecoversSubPixelPlaneDisparity) {
  const cv::Mat left = texture({320, 240}, 3);
  const cv::Mat right = shift_left(left, 12.25);
  Disparity::Params p;
  p.matcher = GetParam();
  Disparity disparity(p);
  cv::Mat d;
  disparity.process(left, right, d);
  ASSERT_EQ(d.type(), CV_32FC1);
  // With border padding even the first and last num_disparities columns are matched and
  // checked; only the d columns whose match leaves the image stay invalid.
  int n = 0, close = 0;
  for (int v = 20; v < 220; ++v)
    for (int u = 20; u < 300; ++u) {
      const float x = d.at<float>(v, u);
      if (!is_valid_disparity(x)) continue;
      ++n;
      close += std::abs(x - 12.25f) < 0.3f;
    }
  EXPECT_GT(n, 200 * 280 * 9 / 10);
  EXPECT_GT(close, n * 95 / 100);
}

INSTANTIATE_TEST_SUITE_P(BothMatchers, DisparityMatchers,
                         ::testing::Values(Disparity::Matcher::kBM, Disparity::Matcher::kSGBM));

// The explicit left-right check on a second, mirrored matcher pass (the earlier default),
// without the matcher's own check.
Disparity::Params explicit_check() {
  Disparity::Params p;
  p.left_right_check = true;
  p.matcher_disp12_max_diff = -1;
  return p;
}

// Neither check.
Disparity::Params no_check() {
  Disparity::Params p;
  p.left_right_check = false;
  p.matcher_disp12_max_diff = -1;
  return p;
}

// Background at disparity 8, a foreground square at 24: the strip of background left of the
// square is visible only in the left image. Counts the pixels of that band (left-image
// columns [sq.x - 16, sq.x) see background whose right-image position the square covers) with
// a wrong disparity.
int wrong_in_occluded_band(const cv::Mat& disp, const cv::Rect& sq) {
  int wrong = 0;
  for (int v = sq.y + 10; v < sq.y + sq.height - 10; ++v)
    for (int u = sq.x - 14; u < sq.x - 2; ++u) {
      const float d = disp.at<float>(v, u);
      wrong += is_valid_disparity(d) && std::abs(d - 8.f) > 1.f;
    }
  return wrong;
}

void occlusion_pair(cv::Mat& left, cv::Mat& right);
const cv::Rect kSquare(160, 60, 100, 120);

TEST(Disparity, LeftRightCheckRejectsOcclusion) {
  cv::Mat left, right;
  occlusion_pair(left, right);
  Disparity::Params p = explicit_check();
  p.speckle_window_size = 0;
  cv::Mat with, without;
  Disparity(p).process(left, right, with);
  Disparity::Params q = no_check();
  q.speckle_window_size = 0;
  Disparity(q).process(left, right, without);
  const int wrong_with = wrong_in_occluded_band(with, kSquare);
  const int wrong_without = wrong_in_occluded_band(without, kSquare);
  EXPECT_GT(wrong_without, 50);
  EXPECT_LT(wrong_with, wrong_without / 4);
  // Inside the square the check keeps the correct disparity.
  EXPECT_NEAR(with.at<float>(120, 210), 24.f, 0.5f);
  ASSERT_FALSE(Disparity(no_check()).right_disparity().data);
}

// The default check is the matcher's own (one pass, no right disparity kept): on the same
// scene StereoBM's rejects the occluded band as well. (StereoSGBM's smoothness terms leave only
// ~20 wrong pixels there with or without a check, too few to test a check on.)
TEST(Disparity, MatcherCheckRejectsOcclusion) {
  cv::Mat left, right;
  occlusion_pair(left, right);
  Disparity::Params p;
  ASSERT_EQ(p.matcher, Disparity::Matcher::kBM);
  p.speckle_window_size = 0;
  ASSERT_FALSE(p.left_right_check);
  ASSERT_GE(p.matcher_disp12_max_diff, 0);
  Disparity::Params q = no_check();
  q.speckle_window_size = 0;
  cv::Mat with, without;
  Disparity checked(p);
  checked.process(left, right, with);
  Disparity(q).process(left, right, without);
  const int wrong_with = wrong_in_occluded_band(with, kSquare);
  const int wrong_without = wrong_in_occluded_band(without, kSquare);
  std::cout << "wrong in the occluded band: " << wrong_with << " with the matcher's check, "
            << wrong_without << " without\n";
  EXPECT_GT(wrong_without, 50);
  EXPECT_LT(wrong_with, wrong_without / 4);
  EXPECT_NEAR(with.at<float>(120, 210), 24.f, 0.5f);
  EXPECT_FALSE(checked.right_disparity().data);
  EXPECT_EQ(checked.rejected_by_left_right(), 0);
}

// The occlusion scene of LeftRightCheckRejectsOcclusion: background at 8 px, a square at 24.
void occlusion_pair(cv::Mat& left, cv::Mat& right) {
  const cv::Size size(320, 240);
  const cv::Mat bg = texture(size, 5), fg = texture(size, 6);
  left = bg.clone();
  const cv::Rect sq = kSquare;
  fg(sq).copyTo(left(sq));
  right = shift_left(bg, 8);
  fg(sq).copyTo(right(cv::Rect(sq.x - 24, sq.y, sq.width, sq.height)));
}

// The two matcher passes run as two pool tasks by default; the result must be exactly the
// serial one (same disparities, same right disparity, same rejections), call after call.
TEST_P(DisparityMatchers, ParallelPassesEqualSerial) {
  cv::Mat left, right;
  occlusion_pair(left, right);
  Disparity::Params p = explicit_check();
  p.matcher = GetParam();
  p.parallel_passes = false;
  Disparity serial(p);
  p.parallel_passes = true;
  Disparity parallel(p);
  cv::Mat ds, dp;
  serial.process(left, right, ds);
  for (int i = 0; i < 5; ++i) {
    parallel.process(left, right, dp);
    ASSERT_EQ(cv::norm(dp, ds, cv::NORM_INF), 0.0) << i;
    ASSERT_EQ(cv::norm(parallel.right_disparity(), serial.right_disparity(), cv::NORM_INF), 0.0);
    ASSERT_EQ(parallel.rejected_by_left_right(), serial.rejected_by_left_right());
  }
  EXPECT_GT(serial.rejected_by_left_right(), 0);
}

// The check is the rule of the header: d_L(u) survives when the right disparity at
// lround(u - d_L(u)) is valid and within left_right_max_diff_px.
TEST(Disparity, LeftRightCheckFollowsTheRule) {
  cv::Mat left, right;
  occlusion_pair(left, right);
  Disparity::Params p = explicit_check();
  Disparity checked(p);
  cv::Mat with;
  checked.process(left, right, with);
  p.left_right_check = false;
  cv::Mat raw;
  Disparity(p).process(left, right, raw);
  const cv::Mat& dr = checked.right_disparity();
  int rejected = 0;
  for (int v = 0; v < raw.rows; ++v)
    for (int u = 0; u < raw.cols; ++u) {
      const float d = raw.at<float>(v, u);
      float expect = d;
      if (is_valid_disparity(d)) {
        const long ur = std::lround(static_cast<float>(u) - d);
        const bool ok =
            ur >= 0 && ur < raw.cols && is_valid_disparity(dr.at<float>(v, static_cast<int>(ur))) &&
            std::fabs(d - dr.at<float>(v, static_cast<int>(ur))) <= p.left_right_max_diff_px;
        if (!ok) {
          expect = kInvalidDisparity;
          ++rejected;
        }
      }
      ASSERT_EQ(with.at<float>(v, u), expect) << u << "," << v;
    }
  EXPECT_EQ(checked.rejected_by_left_right(), rejected);
}

// The left-right margin: with the explicit check 255 * (1 - |d_L - d_R| / limit) at every
// valid pixel (right pixel u - d rounded; at least 1) and 0 where invalid; with the matcher's own
// check 0 where invalid (and only there) and full on the square's fronto-parallel interior.
TEST(Disparity, LeftRightMarginFollowsTheRule) {
  cv::Mat left, right;
  occlusion_pair(left, right);
  Disparity expl(explicit_check());
  cv::Mat d;
  expl.process(left, right, d);
  const cv::Mat& m = expl.left_right_margin();
  const cv::Mat& dr = expl.right_disparity();
  ASSERT_EQ(m.size(), d.size());
  const float limit = explicit_check().left_right_max_diff_px;
  int checked = 0, partial = 0;
  for (int v = 0; v < d.rows; ++v)
    for (int u = 0; u < d.cols; ++u) {
      const float dl = d.at<float>(v, u);
      const int got = m.at<uint8_t>(v, u);
      if (!is_valid_disparity(dl)) {
        ASSERT_EQ(got, 0) << u << "," << v;
        continue;
      }
      const int ur = static_cast<int>(std::lround(u - dl));
      const float e = std::fabs(dl - dr.at<float>(v, ur));
      ASSERT_NEAR(got, std::max(1.f, 255.f * (1.f - e / limit)), 1.0f) << u << "," << v;
      ++checked;
      partial += got < 255;
    }
  EXPECT_GT(checked, 10000);
  EXPECT_GT(partial, 0);

  Disparity own{Disparity::Params{}};
  own.process(left, right, d);
  const cv::Mat& m2 = own.left_right_margin();
  cv::Mat invalid = d <= 0, zero = m2 == 0;
  EXPECT_EQ(cv::countNonZero(invalid & (m2 != 0)), 0);
  EXPECT_GT(cv::mean(m2(cv::Rect(195, 100, 30, 40)))[0], 250.0);
  EXPECT_EQ(cv::countNonZero(invalid != zero), 0);
}

TEST(Disparity, BadInputThrows) {
  Disparity d;
  cv::Mat out;
  EXPECT_THROW(d.process(cv::Mat(), cv::Mat(), out), InputError);
  EXPECT_THROW(d.process(cv::Mat(240, 320, CV_8UC1), cv::Mat(240, 300, CV_8UC1), out), InputError);
  EXPECT_THROW(d.process(cv::Mat(240, 320, CV_16UC1), cv::Mat(240, 320, CV_16UC1), out),
               InputError);
  Disparity::Params p;
  p.num_disparities = 20;
  EXPECT_THROW(Disparity{p}, InputError);
}

TEST(Disparity, ReusesOutputBuffer) {
  const cv::Mat left = texture({320, 240}, 9);
  const cv::Mat right = shift_left(left, 6);
  Disparity d;
  cv::Mat out;
  d.process(left, right, out);
  const uchar* data = out.data;
  d.process(left, right, out);
  EXPECT_EQ(out.data, data);
}

}  // namespace
}  // namespace stereoflow
