#include "daemon/core/dense_optical_flow.hpp"

#include <gtest/gtest.h>

#include <limits>

#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

cv::Mat texture(cv::Size size, int seed, double blur = 1.5) {
  cv::Mat noise(size, CV_8UC1);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), blur);
  cv::normalize(noise, noise, 0, 255, cv::NORM_MINMAX);
  return noise;
}

cv::Mat translate(const cv::Mat& img, double dx, double dy) {
  cv::Mat out;
  cv::warpAffine(img, out, cv::Matx23d(1, 0, dx, 0, 1, dy), img.size(), cv::INTER_CUBIC,
                 cv::BORDER_REFLECT);
  return out;
}

cv::Vec2f median_flow(const cv::Mat& flow, const cv::Mat& valid, cv::Rect r) {
  std::vector<float> xs, ys;
  for (int v = r.y; v < r.y + r.height; ++v)
    for (int u = r.x; u < r.x + r.width; ++u)
      if (valid.at<uint8_t>(v, u)) {
        xs.push_back(flow.at<cv::Vec2f>(v, u)[0]);
        ys.push_back(flow.at<cv::Vec2f>(v, u)[1]);
      }
  if (xs.empty()) return {1e9f, 1e9f};
  std::nth_element(xs.begin(), xs.begin() + xs.size() / 2, xs.end());
  std::nth_element(ys.begin(), ys.begin() + ys.size() / 2, ys.end());
  return {xs[xs.size() / 2], ys[ys.size() / 2]};
}

TEST(DenseOpticalFlow, DisFlowPointsBackwardInTime) {
  const cv::Mat prev = texture({320, 240}, 1);
  const cv::Mat curr = translate(prev, 3.0, -2.0);  // content moved by (+3, -2)
  DenseOpticalFlow flow;
  cv::Mat f, valid;
  flow.process(prev, curr, f, valid);
  ASSERT_EQ(f.type(), CV_32FC2);
  const cv::Vec2f m = median_flow(f, valid, {60, 60, 200, 120});
  EXPECT_NEAR(m[0], -3.0f, 0.15f);
  EXPECT_NEAR(m[1], 2.0f, 0.15f);
  EXPECT_GT(cv::countNonZero(valid), 320 * 240 * 8 / 10);
}

// DIS reads an output buffer of the right size and type as an initial flow. Whatever the
// caller's buffer held before (here NaN, what uninitialised memory may hold; DIS used to
// segfault on it) must not change the result: two instances fed the same calls agree, one
// writing into a fresh buffer each time, the other into a NaN-filled one.
TEST(DenseOpticalFlow, OutputBufferContentDoesNotMatter) {
  const cv::Mat prev = texture({320, 240}, 4);
  const cv::Mat curr = translate(prev, 2.0, 1.0);
  DenseOpticalFlow a, b;
  cv::Mat fresh, fresh_valid, reused, reused_valid;
  for (int i = 0; i < 3; ++i) {
    fresh.release();
    a.process(prev, curr, fresh, fresh_valid);
    reused.create(prev.size(), CV_32FC2);
    reused.setTo(cv::Scalar::all(std::numeric_limits<float>::quiet_NaN()));
    b.process(prev, curr, reused, reused_valid);
    EXPECT_EQ(cv::norm(reused, fresh, cv::NORM_INF), 0.0) << i;
    EXPECT_EQ(cv::norm(reused_valid, fresh_valid, cv::NORM_INF), 0.0) << i;
  }
}

// With temporal candidates the previous call's flow seeds DIS; reset() forgets it, and
// without temporal candidates every call is independent of the previous ones.
TEST(DenseOpticalFlow, TemporalCandidatesAndReset) {
  const cv::Mat prev = texture({320, 240}, 6);
  const cv::Mat curr = translate(prev, 1.0, -1.0);
  const cv::Mat other = translate(prev, -4.0, 3.0);
  cv::Mat first, f, v;
  DenseOpticalFlow fresh;
  fresh.process(prev, curr, first, v);
  DenseOpticalFlow seeded;
  seeded.process(prev, other, f, v);  // leaves a different flow behind
  seeded.reset();
  seeded.process(prev, curr, f, v);
  EXPECT_EQ(cv::norm(f, first, cv::NORM_INF), 0.0);
  DenseOpticalFlow::Params p;
  p.temporal_candidates = false;
  DenseOpticalFlow stateless(p), stateless_fresh(p);
  stateless.process(prev, other, f, v);
  stateless.process(prev, curr, f, v);
  cv::Mat g;
  stateless_fresh.process(prev, curr, g, v);
  EXPECT_EQ(cv::norm(f, g, cv::NORM_INF), 0.0);
}

// Backward and forward flow run as two pool tasks by default: exactly the serial result.
TEST(DenseOpticalFlow, ParallelDirectionsEqualSerial) {
  const cv::Mat prev = texture({320, 240}, 5);
  const cv::Mat curr = translate(prev, -1.5, 2.5);
  DenseOpticalFlow::Params p;
  p.parallel_directions = false;
  DenseOpticalFlow serial(p);
  p.parallel_directions = true;
  DenseOpticalFlow parallel(p);
  cv::Mat fs, vs, fp, vp;
  for (int i = 0; i < 5; ++i) {  // in lockstep: each call seeds the next (temporal candidates)
    serial.process(prev, curr, fs, vs);
    parallel.process(prev, curr, fp, vp);
    ASSERT_EQ(cv::norm(fp, fs, cv::NORM_INF), 0.0) << i;
    ASSERT_EQ(cv::norm(vp, vs, cv::NORM_INF), 0.0) << i;
    ASSERT_EQ(cv::norm(parallel.forward_flow(), serial.forward_flow(), cv::NORM_INF), 0.0) << i;
  }
}

TEST(DenseOpticalFlow, ForwardBackwardCheckRejectsOcclusion) {
  // A square moves 8 px right over a static background: the background it covers at t has no
  // match at t-1 visible... the uncovered strip behind it has no consistent match either.
  const cv::Mat bg = texture({320, 240}, 2), fg = texture({320, 240}, 3);
  cv::Mat prev = bg.clone(), curr = bg.clone();
  fg(cv::Rect(100, 80, 80, 80)).copyTo(prev(cv::Rect(100, 80, 80, 80)));
  fg(cv::Rect(100, 80, 80, 80)).copyTo(curr(cv::Rect(108, 80, 80, 80)));
  DenseOpticalFlow::Params p;
  DenseOpticalFlow checked(p);
  p.forward_backward_check = false;
  DenseOpticalFlow unchecked(p);
  cv::Mat f1, v1, f2, v2;
  checked.process(prev, curr, f1, v1);
  unchecked.process(prev, curr, f2, v2);
  // Background at t that was hidden under the square at t-1 (columns 100..107).
  const cv::Rect strip(100, 90, 8, 60);
  EXPECT_LT(cv::countNonZero(v1(strip)), cv::countNonZero(v2(strip)));
  // Square interior: valid and -8 px.
  const cv::Vec2f m = median_flow(f1, v1, {120, 95, 50, 50});
  EXPECT_NEAR(m[0], -8.0f, 0.5f);
  EXPECT_GT(cv::countNonZero(v1(cv::Rect(230, 20, 60, 60))), 3000);
  // The check's margin: 0 exactly where invalid, large where the flow is right; without the
  // check every valid pixel has the full margin.
  const cv::Mat& margin = checked.check_margin();
  ASSERT_EQ(margin.type(), CV_8UC1);
  cv::Mat invalid = v1 == 0, zero_margin = margin == 0;
  EXPECT_EQ(cv::countNonZero(invalid != zero_margin), 0);
  EXPECT_GT(cv::mean(margin(cv::Rect(120, 95, 50, 50)))[0], 200.0);
  EXPECT_LT(cv::mean(margin, v1)[0], 255.0);  // the errors are not all zero
  cv::Mat full = unchecked.check_margin() == 255;
  EXPECT_EQ(cv::countNonZero(full != v2), 0);
}

TEST(DenseOpticalFlow, LucasKanadeOptionMeasuresSmallMotion) {
  const cv::Mat prev = texture({160, 120}, 4, 2.5);
  const cv::Mat curr = translate(prev, 0.4, 0.0);
  DenseOpticalFlow::Params p;
  p.method = DenseOpticalFlow::Method::kLucasKanade;
  p.forward_backward_max_diff_px = 0.5f;
  DenseOpticalFlow flow(p);
  cv::Mat f, valid;
  flow.process(prev, curr, f, valid);
  const cv::Vec2f m = median_flow(f, valid, {30, 30, 100, 60});
  EXPECT_NEAR(m[0], -0.4f, 0.15f);
  EXPECT_NEAR(m[1], 0.0f, 0.1f);
}

TEST(DenseOpticalFlow, BadInputThrows) {
  DenseOpticalFlow flow;
  cv::Mat f, v;
  EXPECT_THROW(flow.process(cv::Mat(), cv::Mat(), f, v), InputError);
  EXPECT_THROW(flow.process(cv::Mat(10, 10, CV_8UC1), cv::Mat(10, 12, CV_8UC1), f, v), InputError);
  DenseOpticalFlow::Params p;
  p.dis_preset = 17;
  EXPECT_THROW(DenseOpticalFlow{p}, InputError);
}

}  // namespace
}  // namespace stereoflow
