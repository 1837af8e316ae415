// DenseLucasKanade against a slow, literal implementation of the legacy cvCalcOpticalFlowLK
// semantics (docs/algorithms/flow_detection.md §1), plus analytic cases.
#include "daemon/core/dense_lk.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

// Straightforward reference: Sobel with replicated border, It = B - A, truncated binomial
// window, Cramer solve with the exact det == 0 normal-flow fallback, everything in double.
void reference_lk(const cv::Mat& a, const cv::Mat& b, int window, cv::Mat& u, cv::Mat& v) {
  const int w = a.cols, h = a.rows;
  auto px = [&](int x, int y) {
    x = std::clamp(x, 0, w - 1);
    y = std::clamp(y, 0, h - 1);
    return static_cast<double>(a.at<uchar>(y, x));
  };
  std::vector<double> ix(w * h), iy(w * h), it(w * h);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      ix[y * w + x] = (px(x + 1, y - 1) - px(x - 1, y - 1)) + 2 * (px(x + 1, y) - px(x - 1, y)) +
                      (px(x + 1, y + 1) - px(x - 1, y + 1));
      iy[y * w + x] = (px(x - 1, y + 1) - px(x - 1, y - 1)) + 2 * (px(x, y + 1) - px(x, y - 1)) +
                      (px(x + 1, y + 1) - px(x + 1, y - 1));
      it[y * w + x] = static_cast<double>(b.at<uchar>(y, x)) - a.at<uchar>(y, x);
    }
  }
  const std::vector<double> k3 = {1, 2, 1}, k5 = {1, 4, 6, 4, 1};
  const std::vector<double>& k = window == 3 ? k3 : k5;
  const int r = window / 2;
  u.create(a.size(), CV_64F);
  v.create(a.size(), CV_64F);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      double sxx = 0, sxy = 0, syy = 0, sxt = 0, syt = 0;
      for (int dy = -r; dy <= r; ++dy) {
        for (int dx = -r; dx <= r; ++dx) {
          const int xx = x + dx, yy = y + dy;
          if (xx < 0 || xx >= w || yy < 0 || yy >= h) continue;  // truncated window
          const double wt = k[dy + r] * k[dx + r];
          const size_t i = static_cast<size_t>(yy * w + xx);
          sxx += wt * ix[i] * ix[i];
          sxy += wt * ix[i] * iy[i];
          syy += wt * iy[i] * iy[i];
          sxt += wt * ix[i] * it[i];
          syt += wt * iy[i] * it[i];
        }
      }
      const double det = sxx * syy - sxy * sxy;
      double uu = 0, vv = 0;
      if (det != 0) {
        uu = 8 * (sxy * syt - syy * sxt) / det;
        vv = 8 * (sxy * sxt - sxx * syt) / det;
      } else {
        const double nx = sxx + sxy, ny = syy + sxy, nn = nx * nx + ny * ny;
        if (nn != 0) {
          uu = -8 * (sxt + syt) * nx / nn;
          vv = -8 * (sxt + syt) * ny / nn;
        }
      }
      u.at<double>(y, x) = uu;
      v.at<double>(y, x) = vv;
    }
  }
}

cv::Mat texture(cv::Size size, double sigma, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat n(size, CV_32F);
  rng.fill(n, cv::RNG::UNIFORM, 0, 255);
  if (sigma > 0) cv::GaussianBlur(n, n, cv::Size(0, 0), sigma);
  cv::normalize(n, n, 0, 255, cv::NORM_MINMAX);
  cv::Mat g;
  n.convertTo(g, CV_8U);
  return g;
}

cv::Mat shifted(const cv::Mat& a, double dx, double dy) {
  cv::Mat out;
  const cv::Matx23d m(1, 0, dx, 0, 1, dy);
  cv::warpAffine(a, out, m, a.size(), cv::INTER_LINEAR, cv::BORDER_REFLECT);
  return out;
}

// Counts pixels where fast and reference disagree beyond rel * max(1, |ref|).
int mismatches(const cv::Mat& fast, const cv::Mat& ref, double rel) {
  int bad = 0;
  for (int y = 0; y < ref.rows; ++y) {
    for (int x = 0; x < ref.cols; ++x) {
      const double r = ref.at<double>(y, x);
      const double f = fast.at<float>(y, x);
      if (!(std::abs(f - r) <= rel * std::max(1.0, std::abs(r)))) ++bad;
    }
  }
  return bad;
}

void expect_matches_reference(const cv::Mat& a, const cv::Mat& b, int window) {
  DenseLucasKanade lk({window});
  cv::Mat vx, vy, ru, rv, q;
  lk.compute(a, b, vx, vy);
  reference_lk(a, b, window, ru, rv);
  EXPECT_EQ(mismatches(vx, ru, 1e-4), 0) << "window " << window;
  EXPECT_EQ(mismatches(vy, rv, 1e-4), 0) << "window " << window;
  lk.speed_squared(a, b, q);
  cv::Mat rq = ru.mul(ru) + rv.mul(rv);
  EXPECT_EQ(mismatches(q, rq, 1e-4), 0) << "window " << window;
}

TEST(DenseLucasKanade, MatchesReferenceOnRandomImages) {
  for (int window : {3, 5}) {
    for (uint64_t seed : {1u, 2u, 3u}) {
      // Raw noise (extreme gradients, many ill-conditioned windows) and smooth texture.
      const cv::Mat a = texture({67, 41}, seed == 1 ? 0.0 : 1.5, seed);
      const cv::Mat b = seed == 3 ? shifted(a, 0.7, -0.4) : texture({67, 41}, 0.0, seed + 10);
      expect_matches_reference(a, b, window);
    }
  }
}

TEST(DenseLucasKanade, MatchesReferenceOnTinyImages) {
  // Fewer rows than the window: every row is a border row.
  for (int window : {3, 5}) {
    for (cv::Size s : {cv::Size(5, 1), cv::Size(3, 2), cv::Size(9, 4)}) {
      expect_matches_reference(texture(s, 0, 5), texture(s, 0, 6), window);
    }
  }
}

TEST(DenseLucasKanade, ExactZeroDeterminantUsesNormalFlow) {
  // A diagonal ramp pattern: Ix == Iy everywhere, so det == 0 exactly at every pixel and the
  // legacy fallback along n = (Sxx+Sxy, Syy+Sxy) decides the flow.
  cv::Mat a(32, 40, CV_8U), b(32, 40, CV_8U);
  for (int y = 0; y < a.rows; ++y) {
    for (int x = 0; x < a.cols; ++x) {
      a.at<uchar>(y, x) = static_cast<uchar>(((x + y) * 37) % 251);
      b.at<uchar>(y, x) = static_cast<uchar>(((x + y + 1) * 37) % 251);
    }
  }
  expect_matches_reference(a, b, 3);
  expect_matches_reference(a, b, 5);
  DenseLucasKanade lk;
  cv::Mat vx, vy;
  lk.compute(a, b, vx, vy);
  // Interior: the flow is along (1, 1) (the gradient direction), not zero.
  int along = 0;
  for (int y = 2; y < 30; ++y) {
    for (int x = 2; x < 38; ++x) {
      if (vx.at<float>(y, x) != 0.f && vx.at<float>(y, x) == vy.at<float>(y, x)) ++along;
    }
  }
  EXPECT_GT(along, 28 * 36 / 2);
}

TEST(DenseLucasKanade, TranslatingPatternGivesSignAndMagnitude) {
  const cv::Mat a = texture({96, 80}, 2.0, 11);
  DenseLucasKanade lk;
  cv::Mat vx, vy;
  const cv::Rect inner(8, 8, 80, 64);
  // Content moves +0.8 px right: B(x) = A(x - 0.8).
  lk.compute(a, shifted(a, 0.8, 0), vx, vy);
  const double mx = cv::mean(vx(inner))[0], my = cv::mean(vy(inner))[0];
  EXPECT_GT(mx, 0.4);
  EXPECT_LT(mx, 1.3);
  EXPECT_LT(std::abs(my), 0.2);
  // Content moves 0.8 px up.
  lk.compute(a, shifted(a, 0, -0.8), vx, vy);
  EXPECT_LT(cv::mean(vy(inner))[0], -0.4);
  EXPECT_GT(cv::mean(vy(inner))[0], -1.3);
  EXPECT_LT(std::abs(cv::mean(vx(inner))[0]), 0.2);
}

TEST(DenseLucasKanade, VerticalEdgeMovingHorizontallyGivesNormalFlow) {
  cv::Mat a(40, 60, CV_8U), b(40, 60, CV_8U);
  for (int x = 0; x < 60; ++x) {
    // Soft step at x = 30 (A) and x = 31 (B): the edge moves one pixel right.
    const auto step = [](double s) { return static_cast<uchar>(40 + 160 / (1 + std::exp(-s))); };
    a.col(x).setTo(step((x - 30) / 1.5));
    b.col(x).setTo(step((x - 31) / 1.5));
  }
  DenseLucasKanade lk;
  cv::Mat vx, vy;
  lk.compute(a, b, vx, vy);
  for (int y = 0; y < 40; ++y) {
    for (int x = 27; x <= 33; ++x) {
      EXPECT_EQ(vy.at<float>(y, x), 0.f) << x << "," << y;  // aperture problem: normal flow only
      EXPECT_GT(vx.at<float>(y, x), 0.3f) << x << "," << y;
      EXPECT_LT(vx.at<float>(y, x), 2.0f) << x << "," << y;
    }
  }
}

TEST(DenseLucasKanade, FlatImageGivesZero) {
  const cv::Mat a(30, 30, CV_8U, cv::Scalar(90));
  const cv::Mat b(30, 30, CV_8U, cv::Scalar(120));  // brightness change, no gradient
  DenseLucasKanade lk({5});
  cv::Mat vx, vy, q;
  lk.compute(a, b, vx, vy);
  EXPECT_EQ(cv::countNonZero(vx), 0);
  EXPECT_EQ(cv::countNonZero(vy), 0);
  lk.speed_squared(a, a, q);
  EXPECT_EQ(cv::countNonZero(q), 0);
}

TEST(DenseLucasKanade, SpeedMaskEqualsThresholdedSpeed) {
  const cv::Mat a = texture({64, 48}, 1.0, 21);
  const cv::Mat b = texture({64, 48}, 1.0, 22);
  DenseLucasKanade lk;
  cv::Mat q, m;
  lk.speed_squared(a, b, q);
  lk.speed_mask(a, b, 5.f, m);
  cv::Mat expected = q > 25.f;
  EXPECT_EQ(cv::countNonZero(expected != m), 0);
  EXPECT_GT(cv::countNonZero(m), 0);
  EXPECT_LT(cv::countNonZero(m), 64 * 48);
}

TEST(DenseLucasKanade, RejectsBadInput) {
  DenseLucasKanade lk;
  cv::Mat vx, vy;
  const cv::Mat a(10, 10, CV_8U, cv::Scalar(1));
  EXPECT_THROW(lk.compute(a, cv::Mat(10, 11, CV_8U), vx, vy), InputError);
  EXPECT_THROW(lk.compute(a, cv::Mat(10, 10, CV_16U), vx, vy), InputError);
  EXPECT_THROW(lk.compute(cv::Mat(), cv::Mat(), vx, vy), InputError);
  EXPECT_THROW(DenseLucasKanade({4}), InputError);
}

}  // namespace
}  // namespace stereoflow
