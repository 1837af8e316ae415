#include "daemon/core/dense_lk.hpp"

#include <algorithm>
#include <cstdint>
#include <string>

#include "daemon/core/input_error.hpp"
#include "daemon/core/simd_clones.hpp"

// -fno-trapping-math lets GCC if-convert the det == 0 selects; it changes no value (nothing here
// traps), only what the optimiser may assume. All window-3 arithmetic is exact integer arithmetic
// held in float/double, so the SSE2 and AVX2 clones (simd_clones.hpp) give identical results.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-trapping-math")
#endif

namespace stereoflow {

namespace {

constexpr size_t kAlignFloats = 16;

size_t round_up(size_t n, size_t a) { return (n + a - 1) / a * a; }

// Vertical Sobel parts of row k with one replicated pixel each side, then Ix, Iy, It and the five
// products written at offset r (the r pixels of padding each side stay 0: truncated window).
STEREOFLOW_CLONES
void row_products(const uchar* __restrict am, const uchar* __restrict a0,
                  const uchar* __restrict ap, const uchar* __restrict b0, int w, int r,
                  float* __restrict sv, float* __restrict dv, float* __restrict p0,
                  float* __restrict p1, float* __restrict p2, float* __restrict p3,
                  float* __restrict p4) {
  for (int x = 0; x < w; ++x) {
    sv[x + 1] = static_cast<float>(am[x] + 2 * a0[x] + ap[x]);
    dv[x + 1] = static_cast<float>(ap[x] - am[x]);
  }
  sv[0] = sv[1];
  dv[0] = dv[1];
  sv[w + 1] = sv[w];
  dv[w + 1] = dv[w];
  p0 += r;
  p1 += r;
  p2 += r;
  p3 += r;
  p4 += r;
  for (int x = 0; x < w; ++x) {
    const float ix = sv[x + 2] - sv[x];
    const float iy = dv[x] + 2.0f * dv[x + 1] + dv[x + 2];
    const float it = static_cast<float>(static_cast<int>(b0[x]) - static_cast<int>(a0[x]));
    p0[x] = ix * ix;
    p1[x] = ix * iy;
    p2[x] = iy * iy;
    p3[x] = ix * it;
    p4[x] = iy * it;
  }
}

STEREOFLOW_CLONES
void row_hsum3(const float* __restrict p, float* __restrict d, int w) {
  for (int x = 0; x < w; ++x) d[x] = p[x] + 2.0f * p[x + 1] + p[x + 2];
}

STEREOFLOW_CLONES
void row_hsum5(const float* __restrict p, float* __restrict d, int w) {
  for (int x = 0; x < w; ++x) {
    d[x] = (p[x] + p[x + 4]) + 4.0f * (p[x + 1] + p[x + 3]) + 6.0f * p[x + 2];
  }
}

STEREOFLOW_CLONES
void row_vsum3(const float* __restrict a, const float* __restrict b, const float* __restrict c,
               float* __restrict d, int w) {
  for (int x = 0; x < w; ++x) d[x] = a[x] + 2.0f * b[x] + c[x];
}

STEREOFLOW_CLONES
void row_vsum5(const float* __restrict a, const float* __restrict b, const float* __restrict c,
               const float* __restrict e, const float* __restrict f, float* __restrict d, int w) {
  for (int x = 0; x < w; ++x) d[x] = (a[x] + f[x]) + 4.0f * (b[x] + e[x]) + 6.0f * c[x];
}

// Cramer solve. det and the two numerators need ~48-bit products of the (exact integer) sums,
// so they are formed in double, which makes `det == 0` the exact test; everything after that is
// float. The det == 0 branch is folded into one division: (A_u, A_v, D) is the numerator and
// denominator of either the full solve or the normal-flow fallback n = (Sxx+Sxy, Syy+Sxy),
// (u, v) = -8(Sxt+Syt) n/|n|^2; with n = 0 both numerators are 0 and D is set to 1.
#define STEREOFLOW_LK_SOLVE(x)                                                 \
  const float fxx = s0[x], fxy = s1[x], fyy = s2[x], fxt = s3[x], fyt = s4[x]; \
  const double sxx = fxx, sxy = fxy, syy = fyy, sxt = fxt, syt = fyt;          \
  const double det = sxx * syy - sxy * sxy;                                    \
  const float fdet = static_cast<float>(det);                                  \
  const float fnu = static_cast<float>(sxy * syt - syy * sxt);                 \
  const float fnv = static_cast<float>(sxy * sxt - sxx * syt);                 \
  const float nx = fxx + fxy, ny = fyy + fxy;                                  \
  const float nn = nx * nx + ny * ny;                                          \
  const float st = fxt + fyt;                                                  \
  const float gu = -st * nx, gv = -st * ny;                                    \
  const bool singular = fdet == 0.0f;                                          \
  const float au = singular ? gu : fnu;                                        \
  const float av = singular ? gv : fnv;                                        \
  const float d0 = singular ? nn : fdet;                                       \
  const float den = d0 == 0.0f ? 1.0f : d0;

STEREOFLOW_CLONES
void row_solve_flow(const float* __restrict s0, const float* __restrict s1,
                    const float* __restrict s2, const float* __restrict s3,
                    const float* __restrict s4, float* __restrict u, float* __restrict v, int w) {
  for (int x = 0; x < w; ++x) {
    STEREOFLOW_LK_SOLVE(x)
    const float inv = 8.0f / den;
    u[x] = au * inv;
    v[x] = av * inv;
  }
}

STEREOFLOW_CLONES
void row_solve_speed(const float* __restrict s0, const float* __restrict s1,
                     const float* __restrict s2, const float* __restrict s3,
                     const float* __restrict s4, float* __restrict q, int w) {
  for (int x = 0; x < w; ++x) {
    STEREOFLOW_LK_SOLVE(x)
    q[x] = 64.0f * (au * au + av * av) / (den * den);
  }
}

STEREOFLOW_CLONES
void row_solve_mask(const float* __restrict s0, const float* __restrict s1,
                    const float* __restrict s2, const float* __restrict s3,
                    const float* __restrict s4, float thr_sq, uchar* __restrict m, int w) {
  for (int x = 0; x < w; ++x) {
    STEREOFLOW_LK_SOLVE(x)
    const float q = 64.0f * (au * au + av * av) / (den * den);
    m[x] = q > thr_sq ? 255 : 0;
  }
}

#undef STEREOFLOW_LK_SOLVE

}  // namespace

DenseLucasKanade::DenseLucasKanade() : DenseLucasKanade(Params{}) {}

DenseLucasKanade::DenseLucasKanade(const Params& p) : params_(p) {
  if (p.window != 3 && p.window != 5) {
    throw InputError("DenseLucasKanade.window", "must be 3 or 5, got " + std::to_string(p.window));
  }
}

void DenseLucasKanade::check(const cv::Mat& prev, const cv::Mat& curr) const {
  if (prev.empty() || curr.empty()) throw InputError("DenseLucasKanade", "empty image");
  if (prev.type() != CV_8UC1 || curr.type() != CV_8UC1) {
    throw InputError("DenseLucasKanade", "images must be CV_8UC1");
  }
  if (prev.size() != curr.size()) {
    throw InputError("DenseLucasKanade", "previous and current images differ in size");
  }
}

void DenseLucasKanade::ensure_buffers(int width) {
  if (width == width_ && !buf_.empty()) return;
  width_ = width;
  const int r = params_.window / 2;
  row_stride_ = round_up(static_cast<size_t>(width) + 2 * static_cast<size_t>(r) + 2, kAlignFloats);
  const size_t slots = static_cast<size_t>(2 * r + 1);
  // sv, dv, 5 products, ring (slots x 5), 5 sums, one zero row.
  const size_t rows = 2 + 5 + slots * 5 + 5 + 1;
  buf_.assign(rows * row_stride_ + kAlignFloats, 0.0f);
  float* base = buf_.data();
  const auto misalign = reinterpret_cast<uintptr_t>(base) % (kAlignFloats * sizeof(float));
  if (misalign != 0) base += (kAlignFloats * sizeof(float) - misalign) / sizeof(float);
  sv_ = base;
  dv_ = base + row_stride_;
  for (size_t c = 0; c < 5; ++c) prod_[c] = base + (2 + c) * row_stride_;
  ring_ = base + 7 * row_stride_;
  for (size_t c = 0; c < 5; ++c) sums_[c] = ring_ + (slots * 5 + c) * row_stride_;
  zero_row_ = ring_ + (slots * 5 + 5) * row_stride_;
}

void DenseLucasKanade::sweep(const cv::Mat& prev, const cv::Mat& curr, Output what, cv::Mat& out0,
                             cv::Mat* out1, float threshold_sq) {
  const int r = params_.window / 2;
  const int slots = 2 * r + 1;
  const int w = prev.cols;
  const int h = prev.rows;
  const size_t rs = row_stride_;
  auto slot = [&](int row, int c) -> const float* {
    if (row < 0 || row >= h) return zero_row_;
    return ring_ + (static_cast<size_t>(row % slots) * 5 + static_cast<size_t>(c)) * rs;
  };
  // Vertical binomial sum of the windowed rows around y, then the per-pixel solve.
  auto emit = [&](int y) {
    for (int c = 0; c < 5; ++c) {
      if (r == 1) {
        row_vsum3(slot(y - 1, c), slot(y, c), slot(y + 1, c), sums_[c], w);
      } else {
        row_vsum5(slot(y - 2, c), slot(y - 1, c), slot(y, c), slot(y + 1, c), slot(y + 2, c),
                  sums_[c], w);
      }
    }
    switch (what) {
      case Output::kFlow:
        row_solve_flow(sums_[0], sums_[1], sums_[2], sums_[3], sums_[4], out0.ptr<float>(y),
                       out1->ptr<float>(y), w);
        break;
      case Output::kSpeedSquared:
        row_solve_speed(sums_[0], sums_[1], sums_[2], sums_[3], sums_[4], out0.ptr<float>(y), w);
        break;
      case Output::kMask:
        row_solve_mask(sums_[0], sums_[1], sums_[2], sums_[3], sums_[4], threshold_sq,
                       out0.ptr<uchar>(y), w);
        break;
    }
  };

  for (int k = 0; k < h; ++k) {
    row_products(prev.ptr<uchar>(std::max(k - 1, 0)), prev.ptr<uchar>(k),
                 prev.ptr<uchar>(std::min(k + 1, h - 1)), curr.ptr<uchar>(k), w, r, sv_, dv_,
                 prod_[0], prod_[1], prod_[2], prod_[3], prod_[4]);
    float* const dst = ring_ + static_cast<size_t>(k % slots) * 5 * rs;
    for (size_t c = 0; c < 5; ++c) {
      if (r == 1) {
        row_hsum3(prod_[c], dst + c * rs, w);
      } else {
        row_hsum5(prod_[c], dst + c * rs, w);
      }
    }
    if (k >= r) emit(k - r);
  }
  for (int y = std::max(0, h - r); y < h; ++y) emit(y);
}

void DenseLucasKanade::compute(const cv::Mat& prev, const cv::Mat& curr, cv::Mat& vx, cv::Mat& vy) {
  check(prev, curr);
  vx.create(prev.size(), CV_32FC1);
  vy.create(prev.size(), CV_32FC1);
  ensure_buffers(prev.cols);
  sweep(prev, curr, Output::kFlow, vx, &vy, 0.f);
}

void DenseLucasKanade::speed_squared(const cv::Mat& prev, const cv::Mat& curr, cv::Mat& speed_sq) {
  check(prev, curr);
  speed_sq.create(prev.size(), CV_32FC1);
  ensure_buffers(prev.cols);
  sweep(prev, curr, Output::kSpeedSquared, speed_sq, nullptr, 0.f);
}

void DenseLucasKanade::speed_mask(const cv::Mat& prev, const cv::Mat& curr, float threshold_px,
                                  cv::Mat& mask) {
  check(prev, curr);
  mask.create(prev.size(), CV_8UC1);
  ensure_buffers(prev.cols);
  sweep(prev, curr, Output::kMask, mask, nullptr, threshold_px * threshold_px);
}

}  // namespace stereoflow
