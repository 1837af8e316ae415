// SeededComponents (run-length labelling) against a straightforward 8-connected flood fill, on
// random masks of several densities and widths (word boundaries, odd widths), with separate and
// shared seed/grow masks and in place.
#include "daemon/core/seeded_components.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {
namespace {

// Reference: 255 on the 8-connected components of (seed | grow) that contain a seed pixel and
// have at least min_px pixels (the change cue's former flood fill).
// With length > 0, also only components whose pixels' x·dx + y·dy span at least length − 1.
cv::Mat reference(const cv::Mat& seed, const cv::Mat& grow, int min_px, float dx = 0, float dy = 1,
                  float length = 0) {
  const int w = seed.cols, h = seed.rows;
  cv::Mat visit(seed.size(), CV_8UC1, cv::Scalar(0)), out(seed.size(), CV_8UC1, cv::Scalar(0));
  std::vector<cv::Point> comp;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      if (!seed.at<uint8_t>(y, x) || visit.at<uint8_t>(y, x)) continue;
      comp.clear();
      comp.emplace_back(x, y);
      visit.at<uint8_t>(y, x) = 1;
      for (size_t i = 0; i < comp.size(); ++i) {
        const cv::Point p = comp[i];
        for (int oy = -1; oy <= 1; ++oy) {
          for (int ox = -1; ox <= 1; ++ox) {
            const int qx = p.x + ox, qy = p.y + oy;
            if (qx < 0 || qy < 0 || qx >= w || qy >= h || visit.at<uint8_t>(qy, qx)) continue;
            if (!seed.at<uint8_t>(qy, qx) && !grow.at<uint8_t>(qy, qx)) continue;
            visit.at<uint8_t>(qy, qx) = 1;
            comp.emplace_back(qx, qy);
          }
        }
      }
      float lo = 1e30f, hi = -1e30f;
      for (const cv::Point& p : comp) {
        lo = std::min(lo, static_cast<float>(p.x) * dx + static_cast<float>(p.y) * dy);
        hi = std::max(hi, static_cast<float>(p.x) * dx + static_cast<float>(p.y) * dy);
      }
      if (length > 0 && hi - lo + 1 < length) continue;
      if (static_cast<int>(comp.size()) >= min_px)
        for (const cv::Point& p : comp) out.at<uint8_t>(p) = 255;
    }
  }
  return out;
}

// Random mask: blobs of a given density (value v where set), so that components of all sizes occur.
cv::Mat random_mask(cv::Size size, double density, int blur, uint8_t v, cv::RNG& rng) {
  cv::Mat noise(size, CV_32FC1);
  rng.fill(noise, cv::RNG::UNIFORM, 0.0, 1.0);
  if (blur > 1) {
    cv::Mat tmp = noise.clone();
    for (int y = 0; y < size.height; ++y)
      for (int x = 0; x < size.width; ++x) {
        float s = 0;
        int c = 0;
        for (int dy = 0; dy < blur; ++dy)
          for (int dx = 0; dx < blur; ++dx) {
            const int yy = std::min(y + dy, size.height - 1), xx = std::min(x + dx, size.width - 1);
            s += tmp.at<float>(yy, xx);
            ++c;
          }
        noise.at<float>(y, x) = s / static_cast<float>(c);
      }
  }
  // Threshold at the density's quantile.
  std::vector<float> all(noise.begin<float>(), noise.end<float>());
  std::nth_element(all.begin(), all.begin() + static_cast<long>((1 - density) * (all.size() - 1)),
                   all.end());
  const float t = all[static_cast<size_t>((1 - density) * (all.size() - 1))];
  cv::Mat m(size, CV_8UC1);
  for (int y = 0; y < size.height; ++y)
    for (int x = 0; x < size.width; ++x) m.at<uint8_t>(y, x) = noise.at<float>(y, x) > t ? v : 0;
  return m;
}

TEST(SeededComponents, MatchesFloodFillOnRandomMasks) {
  cv::RNG rng(7);
  SeededComponents sc;
  const cv::Size sizes[] = {{1, 1},   {1, 9},    {9, 1},    {63, 20},  {64, 17},
                            {65, 33}, {128, 40}, {130, 31}, {200, 120}};
  int cases = 0, kept_pixels = 0;
  for (const cv::Size& size : sizes) {
    for (double seed_density : {0.01, 0.05, 0.3}) {
      for (double grow_density : {0.0, 0.2, 0.5, 0.9}) {
        for (int blur : {1, 3}) {
          const cv::Mat seed = random_mask(size, seed_density, blur, 255, rng);
          cv::Mat grow = random_mask(size, grow_density, blur, 1, rng);  // any non-zero counts
          for (int min_px : {1, 5, 16, 32}) {
            const cv::Mat want = reference(seed, grow, min_px);
            cv::Mat got;
            sc.filter(seed, grow, min_px, got);
            ASSERT_EQ(cv::norm(want, got, cv::NORM_INF), 0)
                << size << " seed " << seed_density << " grow " << grow_density << " blur " << blur
                << " min " << min_px;
            // grow = seed: a plain size filter.
            const cv::Mat want_self = reference(seed, seed, min_px);
            sc.filter(seed, seed, min_px, got);
            ASSERT_EQ(cv::norm(want_self, got, cv::NORM_INF), 0) << size << " self, min " << min_px;
            // In place (dst = seed).
            cv::Mat inplace = seed.clone();
            sc.filter(inplace, grow, min_px, inplace);
            ASSERT_EQ(cv::norm(want, inplace, cv::NORM_INF), 0)
                << size << " in place, min " << min_px;
            // The length test down and across (integer projections: exact either way).
            for (const cv::Point2f d : {cv::Point2f(0, 1), cv::Point2f(1, 0)}) {
              const cv::Mat want_len = reference(seed, grow, min_px, d.x, d.y, 6.f);
              sc.filter(seed, grow, min_px, got, {d.x, d.y, 6.f});
              ASSERT_EQ(cv::norm(want_len, got, cv::NORM_INF), 0)
                  << size << " length along " << d << ", min " << min_px;
            }
            kept_pixels += cv::countNonZero(want);
            ++cases;
          }
        }
      }
    }
  }
  EXPECT_GT(cases, 500);
  EXPECT_GT(kept_pixels, 0);  // the comparison is not between empty masks only
}

TEST(SeededComponents, DiagonalTouchConnectsAndUnseededComponentsAreDropped) {
  // Two 3-pixel diagonal chains touching only at corners form one 8-connected component.
  cv::Mat seed(5, 70, CV_8UC1, cv::Scalar(0)), grow(5, 70, CV_8UC1, cv::Scalar(0));
  seed.at<uint8_t>(0, 62) = 255;
  grow.at<uint8_t>(1, 63) = 255;  // across the 64-pixel word boundary
  grow.at<uint8_t>(2, 64) = 255;
  grow.at<uint8_t>(3, 65) = 255;
  grow.at<uint8_t>(4, 0) = 255;  // unseeded: dropped
  SeededComponents sc;
  cv::Mat out;
  sc.filter(seed, grow, 4, out);
  EXPECT_EQ(cv::countNonZero(out), 4);
  EXPECT_EQ(out.at<uint8_t>(3, 65), 255);
  EXPECT_EQ(out.at<uint8_t>(4, 0), 0);
  sc.filter(seed, grow, 5, out);
  EXPECT_EQ(cv::countNonZero(out), 0);
}

// The length test: a 1 x 30 vertical line reaches 30 px down and 1 px across; a 10 x 10 block
// 10 px either way; a tilted line (45 degrees, 25 px) 25 px along its own direction.
TEST(SeededComponents, MinExtentKeepsComponentsLongEnoughAlongTheDirection) {
  cv::Mat m(100, 100, CV_8UC1, cv::Scalar(0));
  m(cv::Rect(10, 10, 1, 30)).setTo(255);                             // vertical line
  m(cv::Rect(50, 10, 10, 10)).setTo(255);                            // compact block, 100 px
  for (int i = 0; i < 25; ++i) m.at<uint8_t>(60 + i, 20 + i) = 255;  // diagonal line
  SeededComponents sc;
  cv::Mat out;
  auto kept = [&](cv::Rect r) { return cv::countNonZero(out(r)); };
  sc.filter(m, m, 20, out);
  EXPECT_EQ(cv::countNonZero(out), 30 + 100 + 25) << "no length test: every component of >= 20 px";
  sc.filter(m, m, 20, out, {0.f, 1.f, 24.f});
  EXPECT_EQ(kept(cv::Rect(10, 10, 1, 30)), 30) << "30 px down: kept";
  EXPECT_EQ(kept(cv::Rect(50, 10, 10, 10)), 0) << "10 px down: dropped though it has 100 px";
  EXPECT_EQ(kept(cv::Rect(20, 60, 25, 25)), 25) << "25 px down: kept";
  sc.filter(m, m, 20, out, {1.f, 0.f, 24.f});
  EXPECT_EQ(cv::countNonZero(out), 25) << "across: only the diagonal reaches 24 px";
  const float r = std::sqrt(0.5f);
  sc.filter(m, m, 20, out, {r, r, 30.f});
  EXPECT_EQ(kept(cv::Rect(20, 60, 25, 25)), 25)
      << "along the diagonal it reaches 24 * sqrt(2) + 1 = 34.9 px";
  EXPECT_EQ(kept(cv::Rect(10, 10, 1, 30)), 0)
      << "the vertical line reaches 29 / sqrt(2) + 1 = 21.5 px";
}

}  // namespace
}  // namespace stereoflow
