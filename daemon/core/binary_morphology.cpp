#include "daemon/core/binary_morphology.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/core/simd_clones.hpp"

namespace stereoflow {

namespace {

int reflect101(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) {
    if (i < 0) i = -i;
    if (i >= n) i = 2 * n - 2 - i;
  }
  return i;
}

STEREOFLOW_CLONES void to01(const uint8_t* __restrict s, uint8_t* __restrict d, int n) {
  for (int x = 0; x < n; ++x) d[x] = s[x] != 0;
}
STEREOFLOW_CLONES void span_max(const uint8_t* __restrict c, uint8_t* __restrict d, size_t n,
                                size_t off) {
  for (size_t x = 0; x < n; ++x) d[x] = c[x] > c[x + off] ? c[x] : c[x + off];
}
STEREOFLOW_CLONES void span_min(const uint8_t* __restrict c, uint8_t* __restrict d, size_t n,
                                size_t off) {
  for (size_t x = 0; x < n; ++x) d[x] = c[x] < c[x + off] ? c[x] : c[x + off];
}
STEREOFLOW_CLONES void count_add(uint16_t* __restrict cnt, const uint8_t* __restrict t, int w) {
  for (int x = 0; x < w; ++x) cnt[x] = static_cast<uint16_t>(cnt[x] + t[x]);
}
STEREOFLOW_CLONES void count_sub(uint16_t* __restrict cnt, const uint8_t* __restrict t, int w) {
  for (int x = 0; x < w; ++x) cnt[x] = static_cast<uint16_t>(cnt[x] - t[x]);
}
STEREOFLOW_CLONES void count_any(const uint16_t* __restrict cnt, uint8_t* __restrict o, int w) {
  for (int x = 0; x < w; ++x) o[x] = cnt[x] != 0 ? 255 : 0;
}
STEREOFLOW_CLONES void count_all(const uint16_t* __restrict cnt, uint16_t n, uint8_t* __restrict o,
                                 int w) {
  for (int x = 0; x < w; ++x) o[x] = cnt[x] == n ? 255 : 0;
}
STEREOFLOW_CLONES void count_slide(uint16_t* __restrict cnt, const uint8_t* __restrict add,
                                   const uint8_t* __restrict rem, int w) {
  for (int x = 0; x < w; ++x)
    cnt[x] = static_cast<uint16_t>(cnt[x] + (add[x] != 0) - (rem[x] != 0));
}
// floor(255 c / k + 1/2): fractions are multiples of 1/(2k), far above float error (k <= 1000).
STEREOFLOW_CLONES void count_mean(const uint16_t* __restrict cnt, float scale,
                                  uint8_t* __restrict o, int w) {
  for (int x = 0; x < w; ++x)
    o[x] = static_cast<uint8_t>(static_cast<int>(static_cast<float>(cnt[x]) * scale + 0.5002f));
}

// o = m where cnt >= cmin, else 0.
STEREOFLOW_CLONES void gate_by_count(const uint16_t* __restrict cnt, uint16_t cmin,
                                     const uint8_t* __restrict m, uint8_t* __restrict o, int w) {
  for (int x = 0; x < w; ++x)
    o[x] = static_cast<uint8_t>(m[x] & static_cast<uint8_t>(-static_cast<int>(cnt[x] >= cmin)));
}

void check_mask(const cv::Mat& src, const char* where) {
  if (src.empty() || src.type() != CV_8UC1)
    throw InputError(where, "mask must be a non-empty CV_8UC1");
}

}  // namespace

BinaryMorphology::BinaryMorphology() = default;

// Running max (or min) by doubling spans: after level k each entry holds the op over 2^k
// entries, and any window length is covered by two overlapping power-of-two spans. Every pass is
// a plain vectorisable byte loop.
void BinaryMorphology::horizontal(const cv::Mat& src, int rx, bool max_filter) {
  const int w = src.cols, h = src.rows;
  tmp_.create(src.size(), CV_8UC1);
  const size_t len = static_cast<size_t>(w + 2 * rx);
  if (row_a_.size() < len) {
    row_a_.resize(len);
    row_b_.resize(len);
  }
  const uint8_t neutral = max_filter ? 0 : 1;
  const int win = 2 * rx + 1;
  for (int y = 0; y < h; ++y) {
    const uint8_t* s = src.ptr<uint8_t>(y);
    uint8_t* out = tmp_.ptr<uint8_t>(y);
    if (rx == 0) {
      to01(s, out, w);
      continue;
    }
    uint8_t* cur = row_a_.data();
    uint8_t* nxt = row_b_.data();
    std::fill(cur, cur + rx, neutral);
    std::fill(cur + rx + w, cur + len, neutral);
    to01(s, cur + rx, w);
    int span = 1;
    size_t valid = len;  // entries of cur that hold a full span
    while (span * 2 <= win) {
      const size_t n = valid - static_cast<size_t>(span);
      if (max_filter) {
        span_max(cur, nxt, n, static_cast<size_t>(span));
      } else {
        span_min(cur, nxt, n, static_cast<size_t>(span));
      }
      std::swap(cur, nxt);
      valid = n;
      span *= 2;
    }
    const size_t off = static_cast<size_t>(win - span);
    if (max_filter) {
      span_max(cur, out, static_cast<size_t>(w), off);
    } else {
      span_min(cur, out, static_cast<size_t>(w), off);
    }
  }
}

// Sliding per-column count of set pixels over the in-image rows of the window.
void BinaryMorphology::vertical(cv::Mat& dst, int ry, bool max_filter, int rows) {
  const int w = tmp_.cols, h = rows;
  dst.create(tmp_.size(), CV_8UC1);
  if (count_.size() < static_cast<size_t>(w)) count_.resize(static_cast<size_t>(w));
  uint16_t* __restrict cnt = count_.data();
  std::fill(cnt, cnt + w, 0);
  for (int j = 0; j <= std::min(ry, h - 1); ++j) count_add(cnt, tmp_.ptr<uint8_t>(j), w);
  for (int y = 0; y < h; ++y) {
    uint8_t* o = dst.ptr<uint8_t>(y);
    if (max_filter) {
      count_any(cnt, o, w);
    } else {
      const auto n_in = static_cast<uint16_t>(std::min(y + ry, h - 1) - std::max(y - ry, 0) + 1);
      count_all(cnt, n_in, o, w);
    }
    if (y + ry + 1 < h) count_add(cnt, tmp_.ptr<uint8_t>(y + ry + 1), w);
    if (y - ry >= 0) count_sub(cnt, tmp_.ptr<uint8_t>(y - ry), w);
  }
}

void BinaryMorphology::dilate(const cv::Mat& src, cv::Mat& dst, int rx, int ry) {
  check_mask(src, "BinaryMorphology::dilate");
  horizontal(src, std::max(rx, 0), true);
  vertical(dst, std::max(ry, 0), true, src.rows);
}

void BinaryMorphology::erode(const cv::Mat& src, cv::Mat& dst, int rx, int ry) {
  check_mask(src, "BinaryMorphology::erode");
  horizontal(src, std::max(rx, 0), false);
  vertical(dst, std::max(ry, 0), false, src.rows);
}

// OpenCV's own rounding of a box mean of 0/255 pixels, measured once per k by running cv::blur
// on a column with 0..k set pixels (not in the per-frame path).
const std::vector<uint8_t>& BinaryMorphology::mean_lut(int k) {
  if (luts_.size() <= static_cast<size_t>(k)) luts_.resize(static_cast<size_t>(k) + 1);
  std::vector<uint8_t>& lut = luts_[static_cast<size_t>(k)];
  if (!lut.empty()) return lut;
  lut.resize(static_cast<size_t>(k) + 1);
  const int a = k / 2;
  for (int c = 0; c <= k; ++c) {
    cv::Mat col(4 * k + 8, 16, CV_8UC1, cv::Scalar(0));
    const int y0 = 2 * k + 4;  // window of row y0 is rows y0-a .. y0-a+k-1, far from borders
    for (int j = 0; j < c; ++j) col.row(y0 - a + j).setTo(255);
    cv::Mat out;
    cv::blur(col, out, cv::Size(1, k));
    lut[static_cast<size_t>(c)] = out.at<uint8_t>(y0, 8);
  }
  return lut;
}

// Column counts of set pixels over the k rows y - k/2 .. y - k/2 + k - 1 (REFLECT_101) for y = 0.
void BinaryMorphology::start_window_counts(const cv::Mat& src, int k) {
  const int w = src.cols, h = src.rows, a = k / 2;
  if (count_.size() < static_cast<size_t>(w)) count_.resize(static_cast<size_t>(w));
  uint16_t* __restrict cnt = count_.data();
  std::fill(cnt, cnt + w, 0);
  for (int j = 0; j < k; ++j) {
    const uint8_t* __restrict s = src.ptr<uint8_t>(reflect101(-a + j, h));
    for (int x = 0; x < w; ++x) cnt[x] = static_cast<uint16_t>(cnt[x] + (s[x] != 0));
  }
}

// The counts of row y to those of row y + 1.
void BinaryMorphology::slide_window_counts(const cv::Mat& src, int k, int y) {
  const int h = src.rows, a = k / 2;
  count_slide(count_.data(), src.ptr<uint8_t>(reflect101(y - a + k, h)),
              src.ptr<uint8_t>(reflect101(y - a, h)), src.cols);
}

void BinaryMorphology::vertical_mean(const cv::Mat& src, cv::Mat& dst, int k) {
  check_mask(src, "BinaryMorphology::vertical_mean");
  if (k < 1) throw InputError("BinaryMorphology::vertical_mean", "kernel must be >= 1");
  const std::vector<uint8_t>& lut = mean_lut(k);
  const int w = src.cols, h = src.rows;
  dst.create(src.size(), CV_8UC1);
  start_window_counts(src, k);
  const uint16_t* cnt = count_.data();
  // Whether OpenCV rounds halves up (its fixed-point path): then a vectorisable formula equals
  // the table; otherwise the table is used directly.
  bool half_up = k <= 1000;
  for (int c = 0; c <= k; ++c) {
    if (lut[static_cast<size_t>(c)] != (510 * c + k) / (2 * k)) half_up = false;
  }
  const float scale = 255.0f / static_cast<float>(k);
  for (int y = 0; y < h; ++y) {
    uint8_t* o = dst.ptr<uint8_t>(y);
    if (half_up) {
      count_mean(cnt, scale, o, w);
    } else {
      for (int x = 0; x < w; ++x) o[x] = lut[cnt[x]];
    }
    slide_window_counts(src, k, y);
  }
}

void BinaryMorphology::mask_where_vertical_mean(const cv::Mat& src, int k, const cv::Mat& mask,
                                                cv::Mat& dst) {
  check_mask(src, "BinaryMorphology::mask_where_vertical_mean");
  if (mask.type() != CV_8UC1 || mask.size() != src.size()) {
    throw InputError("BinaryMorphology::mask_where_vertical_mean",
                     "mask must be CV_8UC1 of src's size");
  }
  if (k < 1) throw InputError("BinaryMorphology::mask_where_vertical_mean", "kernel must be >= 1");
  const std::vector<uint8_t>& lut = mean_lut(k);
  // The mean is non-zero from the first count whose rounded mean is non-zero on (the table is
  // non-decreasing: checked, else the table is used per pixel).
  int cmin = 0;
  while (cmin <= k && lut[static_cast<size_t>(cmin)] == 0) ++cmin;
  bool monotone = true;
  for (int c = cmin; c <= k; ++c) monotone = monotone && lut[static_cast<size_t>(c)] != 0;
  const int w = src.cols, h = src.rows;
  dst.create(src.size(), CV_8UC1);
  start_window_counts(src, k);
  const uint16_t* cnt = count_.data();
  for (int y = 0; y < h; ++y) {
    const uint8_t* m = mask.ptr<uint8_t>(y);
    uint8_t* o = dst.ptr<uint8_t>(y);
    if (monotone) {
      gate_by_count(cnt, static_cast<uint16_t>(cmin), m, o, w);
    } else {
      for (int x = 0; x < w; ++x) o[x] = lut[cnt[x]] != 0 ? m[x] : 0;
    }
    slide_window_counts(src, k, y);
  }
}

}  // namespace stereoflow
