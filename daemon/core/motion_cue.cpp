#include "daemon/core/motion_cue.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>

#include <Eigen/Dense>

#include "daemon/core/flow_image.hpp"
#include "daemon/core/input_error.hpp"
#include "daemon/core/simd_clones.hpp"

// Hot loops are free functions with SSE2/AVX2 clones (simd_clones.hpp). Sums over a row are
// kept per column (acc[x] += ...) so that they vectorise without reassociating float additions;
// the clones therefore give identical results. -fno-trapping-math lets GCC if-convert selects.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("no-trapping-math")
#endif

namespace stereoflow {

namespace {

constexpr int kHistBins = 256;
constexpr float kHistStep = 0.25f;  // gray levels per histogram bin of |e|
constexpr int kAcc = 7;             // block sums: gx², gxgy, gy², gx r, gy r, r², changed

// Median of |e| from a histogram of kHistStep-wide bins.
float hist_median(const std::vector<int>& hist, int total) {
  int acc = 0;
  for (int i = 0; i < kHistBins; ++i) {
    acc += hist[static_cast<size_t>(i)];
    if (2 * acc >= total) return (static_cast<float>(i) + 0.5f) * kHistStep;
  }
  return kHistBins * kHistStep;
}

// 2x2 mean of `src` (CV_8UC1 or CV_32FC1) into CV_32FC1 `dst` of half the size (floor).
void half_down(const cv::Mat& src, cv::Mat& dst) {
  const int w = src.cols / 2, h = src.rows / 2;
  dst.create(h, w, CV_32FC1);
  for (int y = 0; y < h; ++y) {
    float* __restrict d = dst.ptr<float>(y);
    if (src.type() == CV_8UC1) {
      const uint8_t* __restrict s0 = src.ptr<uint8_t>(2 * y);
      const uint8_t* __restrict s1 = src.ptr<uint8_t>(2 * y + 1);
      for (int x = 0; x < w; ++x) {
        d[x] = 0.25f * static_cast<float>(s0[2 * x] + s0[2 * x + 1] + s1[2 * x] + s1[2 * x + 1]);
      }
    } else {
      const float* __restrict s0 = src.ptr<float>(2 * y);
      const float* __restrict s1 = src.ptr<float>(2 * y + 1);
      for (int x = 0; x < w; ++x)
        d[x] = 0.25f * ((s0[2 * x] + s0[2 * x + 1]) + (s1[2 * x] + s1[2 * x + 1]));
    }
  }
}

// In-place 3x3 binomial blur of a CV_32FC1 image (replicated border), using `tmp` (same size).
// Band-limits the pyramid levels so that central differences and bilinear shifts are accurate;
// without it the fine texture of a 2x2 mean biases the shift estimate by tens of percent.
void binomial_blur(cv::Mat& img, cv::Mat& tmp) {
  const int w = img.cols, h = img.rows;
  tmp.create(img.size(), CV_32FC1);
  for (int y = 0; y < h; ++y) {
    const float* __restrict a = img.ptr<float>(std::max(y - 1, 0));
    const float* __restrict b = img.ptr<float>(y);
    const float* __restrict c = img.ptr<float>(std::min(y + 1, h - 1));
    float* __restrict t = tmp.ptr<float>(y);
    for (int x = 0; x < w; ++x) t[x] = 0.25f * (a[x] + c[x]) + 0.5f * b[x];
  }
  for (int y = 0; y < h; ++y) {
    const float* __restrict t = tmp.ptr<float>(y);
    float* __restrict o = img.ptr<float>(y);
    o[0] = 0.75f * t[0] + 0.25f * t[1];
    for (int x = 1; x < w - 1; ++x) o[x] = 0.25f * (t[x - 1] + t[x + 1]) + 0.5f * t[x];
    o[w - 1] = 0.75f * t[w - 1] + 0.25f * t[w - 2];
  }
}

STEREOFLOW_CLONES void warp_row(const float* __restrict r0, const float* __restrict r1,
                                float* __restrict o, int xb, int xe, float w00, float w01,
                                float w10, float w11) {
  for (int x = xb; x <= xe; ++x)
    o[x] = w00 * r0[x] + w01 * r0[x - 1] + w10 * r1[x] + w11 * r1[x - 1];
}

STEREOFLOW_CLONES void residual_small(const float* __restrict aw, const float* __restrict bb,
                                      float* __restrict e, int xb, int xe, float g) {
  for (int x = xb; x <= xe; ++x) e[x] = bb[x] - g * aw[x];
}

// Per-column sums of the shift normal equations and of the inliers' brightness. (Separate
// pointer parameters: GCC does not vectorise through restrict pointers derived in the body.)
STEREOFLOW_CLONES void gn_row(const float* __restrict aw, const float* __restrict am,
                              const float* __restrict ap, const float* __restrict bb,
                              const float* __restrict e, int xb, int xe, float tau, float g,
                              float* __restrict s0, float* __restrict s1, float* __restrict s2,
                              float* __restrict s3, float* __restrict s4, float* __restrict s5,
                              float* __restrict s6) {
  const float tau2 = tau * tau;
  for (int x = xb; x <= xe; ++x) {
    const float ex = e[x];
    const float in = ex * ex < tau2 ? 1.0f : 0.0f;
    const float jx = -g * 0.5f * (aw[x + 1] - aw[x - 1]) * in;
    const float jy = -g * 0.5f * (ap[x] - am[x]) * in;
    s0[x] += jx * jx;
    s1[x] += jx * jy;
    s2[x] += jy * jy;
    s3[x] += jx * ex;
    s4[x] += jy * ex;
    s5[x] += bb[x] * in;
    s6[x] += aw[x] * in;
  }
}

// Sustained-change helpers, free functions so that the restrict pointers vectorize.
STEREOFLOW_CLONES uint32_t ring_update(const uint8_t* __restrict z, uint8_t* __restrict old,
                                       uint16_t* __restrict sum, int w) {
  uint32_t tot = 0;
  for (int x = 0; x < w; ++x) {
    sum[x] = static_cast<uint16_t>(sum[x] + z[x] - old[x]);
    old[x] = z[x];
    tot += z[x];
  }
  return tot;
}
STEREOFLOW_CLONES void col_add(uint32_t* __restrict col, const uint16_t* __restrict s, int w) {
  for (int x = 0; x < w; ++x) col[x] += s[x];
}
STEREOFLOW_CLONES void col_sub(uint32_t* __restrict col, const uint16_t* __restrict s, int w) {
  for (int x = 0; x < w; ++x) col[x] -= s[x];
}
// col += add − sub (uint32, wrapping as the two separate steps do), then the threshold.
STEREOFLOW_CLONES void col_slide(uint32_t* __restrict col, const uint16_t* __restrict add,
                                 const uint16_t* __restrict sub, uint32_t t,
                                 uint8_t* __restrict out, int w) {
  for (int x = 0; x < w; ++x) {
    const uint32_t c = col[x] + add[x] - sub[x];
    col[x] = c;
    out[x] = c > t ? 255 : 0;
  }
}
STEREOFLOW_CLONES int count_added(const uint8_t* __restrict su, const uint8_t* __restrict so,
                                  int w) {
  int n = 0;
  // Branch-free on 0/255 masks (su and strong are written as 0/255), so that it vectorises.
  for (int x = 0; x < w; ++x) n += (su[x] & ~so[x]) & 1;
  return n;
}
STEREOFLOW_CLONES void col_add_u8(uint32_t* __restrict col, const uint8_t* __restrict z, int w) {
  for (int x = 0; x < w; ++x) col[x] += z[x];
}
STEREOFLOW_CLONES void col_sub_u8(uint32_t* __restrict col, const uint8_t* __restrict z, int w) {
  for (int x = 0; x < w; ++x) col[x] -= z[x];
}
// Where the sustained-only mask su is set and the column sum is <= t: motion (255) -> 0, a
// vacated mark (kVacatedMotion, 1) stays (it is no position either way, and it tells flow
// stereo that the stream left the block). Elsewhere m is unchanged.
STEREOFLOW_CLONES void drop_row_below(uint8_t* __restrict m, const uint8_t* __restrict su,
                                      const uint32_t* __restrict col, uint32_t t, int w) {
  for (int x = 0; x < w; ++x) {
    const uint8_t stale = static_cast<uint8_t>(su[x] & (col[x] > t ? 0 : 255));
    const uint8_t vacated = static_cast<uint8_t>(m[x] == kVacatedMotion ? 255 : 0);
    m[x] = static_cast<uint8_t>(m[x] & (~stale | vacated));
  }
}
// m |= su; su &= ~(m before): su keeps the pixels it added. Returns whether it added any.
STEREOFLOW_CLONES bool add_sustained_row(uint8_t* __restrict m, uint8_t* __restrict su, int w) {
  uint8_t any = 0;
  for (int x = 0; x < w; ++x) {
    const uint8_t add = static_cast<uint8_t>(su[x] & ~m[x]);
    m[x] = static_cast<uint8_t>(m[x] | add);
    su[x] = add;
    any = static_cast<uint8_t>(any | add);
  }
  return any != 0;
}
STEREOFLOW_CLONES void col_threshold(const uint32_t* __restrict col, uint32_t t,
                                     uint8_t* __restrict out, int w) {
  for (int x = 0; x < w; ++x) out[x] = col[x] > t ? 255 : 0;
}

struct NoiseModel {
  float a, b, c, floor2, k2, kw2, kg2;
};

// out[b] = the sum of col[b·bs .. min((b+1)·bs, w) − 1], added left to right as a scalar loop
// over each block would (the same float result), but with the blocks as the inner loop: the
// additions of neighbouring blocks are independent instead of one chain.
void fold_blocks(const float* __restrict col, float* __restrict out, int w, int bs, int nb) {
  std::memset(out, 0, static_cast<size_t>(nb) * sizeof(float));
  const int full = w / bs;  // blocks with bs columns
  for (int j = 0; j < bs; ++j)
    for (int b = 0; b < full; ++b) out[b] += col[b * bs + j];
  for (int b = full; b < nb; ++b)
    for (int x = b * bs; x < w; ++x) out[b] += col[x];
}

// The gradient of the shifted previous frame, the current brightness and the residual
// r = B − g·(A − f·∇A) at x: one definition for the residual pass and the rigidity test's sums.
struct ResidualTerms {
  float gx, gy, ib, r;
};
[[gnu::always_inline]] inline ResidualTerms residual_terms(const int16_t* __restrict am,
                                                           const int16_t* __restrict a0,
                                                           const int16_t* __restrict ap,
                                                           const int16_t* __restrict b0, int x,
                                                           float fx, float fy, float g) {
  const float ia = static_cast<float>(a0[x]) * (1.f / 16);
  const float gx = static_cast<float>(a0[x + 1] - a0[x - 1]) * (1.f / 32);
  const float gy = static_cast<float>(ap[x] - am[x]) * (1.f / 32);
  const float ib = static_cast<float>(b0[x]) * (1.f / 16);
  return {gx, gy, ib, ib - g * (ia - fx * gx - fy * gy)};
}

// The residual pass over one row in two loops. The first, on floats only, gives r², σ² =
// max(a + b·I + c·|∇A|², floor²) and adds the column sums of r² and of the changed pixels (the
// rigidity test's gate on a block). The second turns r², σ² into the byte masks and z. (One loop
// with byte outputs vectorises 32 pixels at a time and spills registers.)
STEREOFLOW_CLONES void residual_floats(const int16_t* __restrict am, const int16_t* __restrict a0,
                                       const int16_t* __restrict ap, const int16_t* __restrict b0,
                                       float* __restrict r2o, float* __restrict s2o, int xb, int xe,
                                       float fx, float fy, float g, NoiseModel nm,
                                       float* __restrict c5, float* __restrict c6) {
  for (int x = xb; x <= xe; ++x) {
    const ResidualTerms t = residual_terms(am, a0, ap, b0, x, fx, fy, g);
    const float m = nm.a + nm.b * t.ib + nm.c * (t.gx * t.gx + t.gy * t.gy);
    const float s2 = m > nm.floor2 ? m : nm.floor2;
    const float r2 = t.r * t.r;
    r2o[x] = r2;
    s2o[x] = s2;
    c5[x] += r2;
    c6[x] += r2 > nm.k2 * s2 ? 1.f : 0.f;
  }
}

// The column sums of the rigidity test's normal equations over [xb, xe] of one row (c0..c4:
// gx², gxgy, gy², gx r, gy r), for the blocks that the test reads.
STEREOFLOW_CLONES void rigid_terms(const int16_t* __restrict am, const int16_t* __restrict a0,
                                   const int16_t* __restrict ap, const int16_t* __restrict b0,
                                   int xb, int xe, float fx, float fy, float g,
                                   float* __restrict c0, float* __restrict c1, float* __restrict c2,
                                   float* __restrict c3, float* __restrict c4) {
  for (int x = xb; x <= xe; ++x) {
    const ResidualTerms t = residual_terms(am, a0, ap, b0, x, fx, fy, g);
    c0[x] += t.gx * t.gx;
    c1[x] += t.gx * t.gy;
    c2[x] += t.gy * t.gy;
    c3[x] += t.gx * t.r;
    c4[x] += t.gy * t.r;
  }
}

// Masks (strong, grow, and weak unless wo is null) of one row, and z = r²/σ² x16 (clamped at
// 255) replacing the ring slot's oldest z in the running sum (as ring_update does); returns the
// strong count, adds Σ z to *ztot.
template <bool kWeak>
[[gnu::always_inline]] inline int residual_masks_body(
    const float* __restrict r2i, const float* __restrict s2i, uint8_t* __restrict so,
    uint8_t* __restrict wo, uint8_t* __restrict go, uint8_t* __restrict old,
    uint16_t* __restrict sum, uint32_t* ztot, int xb, int xe, NoiseModel nm) {
  int changed = 0;
  uint32_t tot = 0;
  for (int x = xb; x <= xe; ++x) {
    const float r2 = r2i[x], s2 = s2i[x];
    const bool st = r2 > nm.k2 * s2;
    so[x] = st ? 255 : 0;
    if constexpr (kWeak) wo[x] = r2 > nm.kw2 * s2 ? 255 : 0;
    go[x] = r2 > nm.kg2 * s2 ? 255 : 0;
    const float z = r2 / s2 * 16.f;
    const auto zq = static_cast<uint8_t>(z < 255.f ? z : 255.f);
    sum[x] = static_cast<uint16_t>(sum[x] + zq - old[x]);
    old[x] = zq;
    tot += zq;
    changed += st ? 1 : 0;
  }
  *ztot += tot;
  return changed;
}
STEREOFLOW_CLONES int residual_masks(const float* __restrict r2i, const float* __restrict s2i,
                                     uint8_t* __restrict so, uint8_t* __restrict wo,
                                     uint8_t* __restrict go, uint8_t* __restrict old,
                                     uint16_t* __restrict sum, uint32_t* ztot, int xb, int xe,
                                     NoiseModel nm) {
  return residual_masks_body<true>(r2i, s2i, so, wo, go, old, sum, ztot, xb, xe, nm);
}
STEREOFLOW_CLONES int residual_masks_no_weak(const float* __restrict r2i,
                                             const float* __restrict s2i, uint8_t* __restrict so,
                                             uint8_t* __restrict go, uint8_t* __restrict old,
                                             uint16_t* __restrict sum, uint32_t* ztot, int xb,
                                             int xe, NoiseModel nm) {
  return residual_masks_body<false>(r2i, s2i, so, nullptr, go, old, sum, ztot, xb, xe, nm);
}

}  // namespace

MotionCue::MotionCue(cv::Size image_size, const Params& p) : size_(image_size) {
  if (image_size.width < 8 || image_size.height < 8) {
    throw InputError("MotionCue", "image must be at least 8x8");
  }
  if (image_size.width > 65535 || image_size.height > 32767) {
    throw InputError("MotionCue", "image must be at most 65535x32767");  // packed flood stack
  }
  set_params(p);
  const size_t w = static_cast<size_t>(size_.width);
  row16_.assign(w + 2, 0);
  rrow_.assign((kAcc + 3) * w, 0.f);  // the column sums, r² and σ² of one row, block sums
  racc_.assign(7 * w, 0.f);
  hist_.assign(kHistBins, 0);
  s_prev_.create(size_, CV_16SC1);
  s_curr_.create(size_, CV_16SC1);
  strong_.create(size_, CV_8UC1);
  weak_.create(size_, CV_8UC1);
  grow_.create(size_, CV_8UC1);
  strong_.setTo(0);
  weak_.setTo(0);
  grow_.setTo(0);
  zrow_.assign(w, 0);
  zcol_.assign(w, 0);
  zsum_.create(size_, CV_16UC1);
  zsum_.setTo(0);
  sust_.create(size_, CV_8UC1);
  sust_.setTo(0);
  for (cv::Mat& z : zring_) {
    z.create(size_, CV_8UC1);
    z.setTo(0);
  }
}

void MotionCue::set_params(const Params& p) {
  if (!(p.change_sigma > 0)) throw InputError("change.change_sigma", "must be > 0");
  if (p.open_height < 0 || p.open_height > 101)
    throw InputError("change.open_height", "must be in [0, 101]");
  if (p.noise_sample_step < 1) throw InputError("change.noise_sample_step", "must be >= 1");
  if (!(p.noise_floor > 0)) throw InputError("change.noise_floor", "must be > 0");
  if (p.rigid_block_px < 2 || p.rigid_block_px > 128)
    throw InputError("change.rigid_block_px", "must be in [2, 128]");
  if (p.rigid_hold_frames < 0) throw InputError("change.rigid_hold_frames", "must be >= 0");
  if (!(p.rigid_min_isotropy >= 0 && p.rigid_min_isotropy <= 1))
    throw InputError("change.rigid_min_isotropy", "must be in [0, 1]");
  if (!(p.grow_sigma >= 0)) throw InputError("change.grow_sigma", "must be >= 0");
  if (p.min_component_px < 1) throw InputError("change.min_component_px", "must be >= 1");
  if (p.sustain_frames < 0 || p.sustain_frames > kMaxSustain)
    throw InputError("change.sustain_frames",
                     "must be in [0, " + std::to_string(kMaxSustain) + "]");
  if (p.sustain_rows < 1 || p.sustain_rows > 101)
    throw InputError("change.sustain_rows", "must be in [1, 101]");
  if (!(p.sustain_factor > 0)) throw InputError("change.sustain_factor", "must be > 0");
  if (p.sustain_min_length_px < 0 || p.sustain_min_length_px > 1000)
    throw InputError("change.sustain_min_length_px", "must be in [0, 1000]");
  if (p.sustain_min_component_px < 1)
    throw InputError("change.sustain_min_component_px", "must be >= 1");
  const bool ring_changed = p.sustain_frames != params_.sustain_frames;
  const bool blocks_changed = p.rigid_block_px != params_.rigid_block_px || bsum_.empty();
  params_ = p;
  const size_t step = static_cast<size_t>(p.noise_sample_step);
  const size_t n_samples = (static_cast<size_t>(size_.width) / step + 1) *
                           (static_cast<size_t>(size_.height) / step + 1);
  samp_q_.resize(n_samples);
  samp_i_.resize(n_samples);
  samp_g_.resize(n_samples);
  if (blocks_changed) {
    bw_ = (size_.width + p.rigid_block_px - 1) / p.rigid_block_px;
    bh_ = (size_.height + p.rigid_block_px - 1) / p.rigid_block_px;
    const size_t nb = static_cast<size_t>(bw_ * bh_);
    bsum_.assign(nb * kAcc, 0.0);
    bcand_.assign(nb, 0);
    bhold_.assign(nb, 0);
    blabel_.assign(nb, -1);
    bstack_.assign(nb, 0);
    bchanged_.assign(nb, 0);
    slice_lo_.assign(static_cast<size_t>(bw_ + bh_ + 2), 0.f);
    slice_hi_.assign(static_cast<size_t>(bw_ + bh_ + 2), 0.f);
  }
  if (ring_changed && !zsum_.empty()) clear_sustain();
}

void MotionCue::clear_sustain() {
  for (cv::Mat& z : zring_)
    if (!z.empty()) z.setTo(0);
  zsum_.setTo(0);
  zframes_ = 0;
  zslot_ = 0;
  have_sust_ = false;
}

// Every member but the parameters, the size, the gravity direction (set from the pose), the
// per-call scratch of morph_ / components_ and sust_y0_ / sust_y1_ (each clean() sets them
// before drop_stale_sustained() reads them).
template <typename Archive>
void MotionCue::state_io(Archive& a) {
  a.io(have_prev_);
  a.io(stats_.shift_px[0]);
  a.io(stats_.shift_px[1]);
  a.io(stats_.gain);
  a.io(stats_.noise_a);
  a.io(stats_.noise_b);
  a.io(stats_.noise_c);
  a.io(stats_.changed_pixels);
  a.io(stats_.rigid_blocks);
  a.io(stats_.sustained_pixels);
  a.io(stats_.mean_z);
  a.io(s_prev_);
  a.io(s_curr_);
  a.io(half_prev_);
  a.io(half_curr_);
  a.io(quarter_prev_);
  a.io(quarter_curr_);
  a.io(warp_q_);
  a.io(err_q_);
  a.io(warp_h_);
  a.io(err_h_);
  a.io(blur_tmp_);
  a.io(blur_tmp_q_);
  a.io(strong_);
  a.io(weak_);
  a.io(grow_);
  a.io(weak_all_set_);
  for (cv::Mat& z : zring_) a.io(z);
  a.io(zsum_);
  a.io(sust_);
  a.io(zrow_);
  a.io(zcol_);
  a.io(zframes_);
  a.io(have_sust_);
  a.io(zslot_);
  a.io(ztotal_);
  a.io(row16_);
  a.io(rrow_);
  a.io(racc_);
  a.io(hist_);
  a.io(dx_);
  a.io(dy_);
  a.io(gain_);
  a.io(margin_);
  a.io(na_);
  a.io(nb_);
  a.io(nc_);
  a.io(have_noise_);
  a.io(samp_q_);
  a.io(samp_i_);
  a.io(samp_g_);
  a.io(bw_);
  a.io(bh_);
  a.io(bsum_);
  a.io(bchanged_);
  a.io(bcand_);
  a.io(bhold_);
  a.io(blabel_);
  a.io(bstack_);
}
template void MotionCue::state_io(StateWriter&);
template void MotionCue::state_io(StateSizer&);
template void MotionCue::state_io(StateReader&);

void MotionCue::reset() {
  have_prev_ = false;
  have_noise_ = false;
  dx_ = dy_ = 0;
  gain_ = 1;
  std::fill(bhold_.begin(), bhold_.end(), 0);
  clear_sustain();
  stats_ = Stats{};
}

void MotionCue::set_gravity_direction_px(cv::Vec2f down) {
  down_ = down;
  // The unit direction the sustained groups' length is measured along (set here, not per frame).
  const float dn = std::hypot(down[0], down[1]);
  along_ = dn > 0 ? cv::Vec2f(down[0] / dn, down[1] / dn) : cv::Vec2f(0.f, 1.f);
}

// 3x3 binomial [1 2 1]^T [1 2 1], unnormalised (x16), replicated border, into CV_16S.
void MotionCue::smooth(const cv::Mat& gray, cv::Mat& out16) {
  const int w = size_.width, h = size_.height;
  uint16_t* __restrict r = row16_.data();
  for (int y = 0; y < h; ++y) {
    const uint8_t* __restrict a = gray.ptr<uint8_t>(std::max(y - 1, 0));
    const uint8_t* __restrict b = gray.ptr<uint8_t>(y);
    const uint8_t* __restrict c = gray.ptr<uint8_t>(std::min(y + 1, h - 1));
    for (int x = 0; x < w; ++x) r[x + 1] = static_cast<uint16_t>(a[x] + 2 * b[x] + c[x]);
    r[0] = r[1];
    r[w + 1] = r[w];
    int16_t* __restrict o = out16.ptr<int16_t>(y);
    for (int x = 0; x < w; ++x) o[x] = static_cast<int16_t>(r[x] + 2 * r[x + 1] + r[x + 2]);
  }
}

void MotionCue::build_pyramid(const cv::Mat& gray) {
  half_down(gray, half_curr_);
  half_down(half_curr_, quarter_curr_);
  binomial_blur(half_curr_, blur_tmp_);
  binomial_blur(quarter_curr_, blur_tmp_q_);
}

// Robust Gauss–Newton for B ≈ g·A(x − d) at one scale. The warp is one bilinear shift for
// the whole image (the same four weights everywhere), so it is four shifted row reads.
void MotionCue::refine_level(const cv::Mat& a, const cv::Mat& b, double scale, int iterations,
                             int first_trimmed, cv::Mat& warp, cv::Mat& err) {
  const int w = a.cols, h = a.rows;
  warp.create(a.size(), CV_32FC1);
  err.create(a.size(), CV_32FC1);
  for (int it = 0; it < iterations; ++it) {
    const double ddx = dx_ / scale, ddy = dy_ / scale;
    const int nx = static_cast<int>(std::floor(ddx)), ny = static_cast<int>(std::floor(ddy));
    const float fx = static_cast<float>(ddx - nx), fy = static_cast<float>(ddy - ny);
    // aw(x) = A(x - d) needs A at x - n and x - n - 1; gradients need aw at x +- 1.
    const int x0 = std::max(2, nx + 2), x1 = std::min(w - 3, w - 3 + nx);
    const int y0 = std::max(2, ny + 2), y1 = std::min(h - 3, h - 3 + ny);
    if (x1 - x0 < 8 || y1 - y0 < 8) {
      dx_ = dy_ = 0;  // shift beyond the image: give up on this frame's motion estimate
      return;
    }
    const float w00 = (1 - fx) * (1 - fy), w01 = fx * (1 - fy), w10 = (1 - fx) * fy, w11 = fx * fy;
    for (int y = y0 - 1; y <= y1 + 1; ++y) {
      warp_row(a.ptr<float>(y - ny) - nx, a.ptr<float>(y - ny - 1) - nx, warp.ptr<float>(y), x0 - 1,
               x1 + 1, w00, w01, w10, w11);
    }
    const float g = static_cast<float>(gain_);
    std::fill(hist_.begin(), hist_.end(), 0);
    int total = 0;
    for (int y = y0; y <= y1; ++y) {
      const float* __restrict aw = warp.ptr<float>(y);
      const float* __restrict bb = b.ptr<float>(y);
      float* __restrict e = err.ptr<float>(y);
      residual_small(aw, bb, e, x0, x1, g);
      if ((y & 1) != 0) continue;  // the robust scale needs a sample, not every pixel
      for (int x = x0; x <= x1; x += 3) {
        const int bin =
            std::min(static_cast<int>(std::abs(e[x]) * (1.0f / kHistStep)), kHistBins - 1);
        ++hist_[static_cast<size_t>(bin)];
        ++total;
      }
    }
    // Inliers: within 4 robust sigmas (the stream and moving objects are outliers). The first
    // iterations use every pixel: before the shift is known its residual is largest on edges,
    // the very pixels that measure it.
    const float tau =
        it < first_trimmed ? 1e30f : std::max(4.0f * 1.4826f * hist_median(hist_, total), 0.5f);
    // Shift: Gauss–Newton on the inliers. Gain: ratio of the inliers' mean brightness, which a
    // bilinear shift does not change (a regression of B on the shifted A would read the
    // interpolation's blur as contrast gain).
    float* acc = racc_.data();
    const size_t wz = static_cast<size_t>(w);
    std::memset(acc, 0, 7 * wz * sizeof(float));
    for (int y = y0; y <= y1; ++y) {
      gn_row(warp.ptr<float>(y), warp.ptr<float>(y - 1), warp.ptr<float>(y + 1), b.ptr<float>(y),
             err.ptr<float>(y), x0, x1, tau, g, acc, acc + wz, acc + 2 * wz, acc + 3 * wz,
             acc + 4 * wz, acc + 5 * wz, acc + 6 * wz);
    }
    double sum[7] = {};
    for (int k = 0; k < 7; ++k) {
      const float* col = acc + static_cast<size_t>(k) * wz;
      for (int x = x0; x <= x1; ++x) sum[k] += col[x];
    }
    const double sxx = sum[0], sxy = sum[1], syy = sum[2], sxe = sum[3], sye = sum[4], sb = sum[5],
                 sa = sum[6];
    if (params_.compensate_motion) {
      const double det = sxx * syy - sxy * sxy;
      if (det > 1e-9 * (sxx + syy) * (sxx + syy) && det > 0) {
        dx_ += scale * (syy * sxe - sxy * sye) / det;
        dy_ += scale * (sxx * sye - sxy * sxe) / det;
      }
    }
    if (params_.compensate_gain && sa > 0) gain_ = sb / sa;
    dx_ = std::clamp(dx_, -32.0, 32.0);
    dy_ = std::clamp(dy_, -32.0, 32.0);
    gain_ = std::clamp(gain_, 0.5, 2.0);
  }
}

void MotionCue::estimate_global() {
  dx_ = dy_ = 0;
  gain_ = 1;
  if (!params_.compensate_motion && !params_.compensate_gain) return;
  refine_level(quarter_prev_, quarter_curr_, 4.0, 3, 1, warp_q_, err_q_);
  refine_level(half_prev_, half_curr_, 2.0, 2, 0, warp_h_, err_h_);
}

// Noise model σ²(I, G) = a + b·I + c·G fitted to r² of a sample grid: trimmed at 4σ of the
// previous model, weighted by 1/σ⁴ (the variance of r²), non-negative coefficients.
void MotionCue::fit_noise() {
  const int w = size_.width, h = size_.height, step = params_.noise_sample_step;
  const int nx = static_cast<int>(std::lround(dx_)), ny = static_cast<int>(std::lround(dy_));
  const float fx = static_cast<float>(dx_ - nx), fy = static_cast<float>(dy_ - ny);
  const float g = static_cast<float>(gain_);
  const int xs = std::max(1, nx + 1), xe = std::min(w - 2, w - 2 + nx);
  const int ys = std::max(1, ny + 1), ye = std::min(h - 2, h - 2 + ny);
  size_t n = 0;
  for (int y = ys; y <= ye; y += step) {
    const int16_t* am = s_prev_.ptr<int16_t>(y - ny - 1);
    const int16_t* a0 = s_prev_.ptr<int16_t>(y - ny);
    const int16_t* ap = s_prev_.ptr<int16_t>(y - ny + 1);
    const int16_t* b0 = s_curr_.ptr<int16_t>(y);
    for (int x = xs; x <= xe && n < samp_q_.size(); x += step) {
      const int xa = x - nx;
      const float ia = a0[xa] * (1.f / 16), gx = (a0[xa + 1] - a0[xa - 1]) * (1.f / 32);
      const float gy = (ap[xa] - am[xa]) * (1.f / 32);
      const float r = b0[x] * (1.f / 16) - g * (ia - fx * gx - fy * gy);
      samp_q_[n] = r * r;
      samp_i_[n] = b0[x] * (1.f / 16);
      samp_g_[n] = gx * gx + gy * gy;
      ++n;
    }
  }
  if (n < 16) return;
  const double floor2 = static_cast<double>(params_.noise_floor) * params_.noise_floor;
  double a = na_, b = nb_, cc = nc_;
  if (!have_noise_) {
    // Start from a constant model at the median (median of chi²(1) = 0.455 σ²).
    std::nth_element(samp_q_.begin(), samp_q_.begin() + static_cast<long>(n / 2),
                     samp_q_.begin() + static_cast<long>(n));
    a = std::max(samp_q_[n / 2] / 0.455, floor2);
    b = cc = 0;
    // nth_element reordered q only: recompute the samples for the fit.
    have_noise_ = true;
    na_ = a;
    nb_ = nc_ = 0;
    fit_noise();
    return;
  }
  for (int iter = 0; iter < 2; ++iter) {
    // Weighted normal equations. The sums are kept in local scalars (each summed in sample
    // order, as into the matrix) so that they stay in registers: accumulating into the Eigen
    // matrix went through memory, one store-forwarded chain per sample.
    double acc[12] = {};  // m row-major (9), then v (3)
    for (size_t i = 0; i < n; ++i) {
      const double s2 = std::max(a + b * samp_i_[i] + cc * samp_g_[i], floor2);
      if (samp_q_[i] > 16.0 * s2) continue;
      const double wt = 1.0 / (s2 * s2);
      const double f[3] = {1.0, samp_i_[i], samp_g_[i]};
      for (int r = 0; r < 3; ++r) {
        acc[9 + r] += wt * f[r] * samp_q_[i];
        for (int k = 0; k < 3; ++k) acc[3 * r + k] += wt * f[r] * f[k];
      }
    }
    Eigen::Matrix3d m;
    Eigen::Vector3d v;
    for (int r = 0; r < 3; ++r) {
      v(r) = acc[9 + r];
      for (int k = 0; k < 3; ++k) m(r, k) = acc[3 * r + k];
    }
    // Non-negative least squares over the few subsets that keep a.
    double best_cost = 1e300, ba = a, bb = 0, bc = 0;
    const int subsets[4][3] = {{1, 1, 1}, {1, 1, 0}, {1, 0, 1}, {1, 0, 0}};
    for (const auto& sub : subsets) {
      int id[3], k = 0;
      for (int j = 0; j < 3; ++j)
        if (sub[j]) id[k++] = j;
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, 3, 3> ms(k, k);
      Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 3, 1> vs(k);
      for (int r = 0; r < k; ++r) {
        vs(r) = v(id[r]);
        for (int q = 0; q < k; ++q) ms(r, q) = m(id[r], id[q]);
      }
      if (!(std::abs(ms.determinant()) > 1e-30)) continue;
      const Eigen::Matrix<double, Eigen::Dynamic, 1, 0, 3, 1> sol = ms.ldlt().solve(vs);
      bool ok = true;
      Eigen::Vector3d full = Eigen::Vector3d::Zero();
      for (int r = 0; r < k; ++r) {
        if (sol(r) < 0) ok = false;
        full(id[r]) = sol(r);
      }
      if (!ok) continue;
      // Weighted LS cost up to a constant: -2 full·v + fullᵀ m full.
      const double cost = -2.0 * full.dot(v) + full.dot(m * full);
      if (cost < best_cost) {
        best_cost = cost;
        ba = full(0);
        bb = full(1);
        bc = full(2);
      }
    }
    a = std::max(ba, floor2);
    b = bb;
    cc = bc;
  }
  na_ = a;
  nb_ = b;
  nc_ = cc;
}

// Full-resolution residual, masks, and the per-block sums of the rigidity test.
void MotionCue::residual_pass(float weak_sigma) {
  const int w = size_.width, h = size_.height, bs = params_.rigid_block_px;
  const int nx = static_cast<int>(std::lround(dx_)), ny = static_cast<int>(std::lround(dy_));
  const float fx = static_cast<float>(dx_ - nx), fy = static_cast<float>(dy_ - ny);
  const float g = static_cast<float>(gain_);
  const int xs = std::max(1, nx + 1), xe = std::min(w - 2, w - 2 + nx);
  const int ys = std::max(1, ny + 1), ye = std::min(h - 2, h - 2 + ny);
  margin_ = std::max({xs, w - 1 - xe, ys, h - 1 - ye});
  const float k2 = params_.change_sigma * params_.change_sigma;
  const float kw2 = weak_sigma * weak_sigma;
  const NoiseModel nm{static_cast<float>(na_),
                      static_cast<float>(nb_),
                      static_cast<float>(nc_),
                      params_.noise_floor * params_.noise_floor,
                      k2,
                      kw2,
                      params_.grow_sigma * params_.grow_sigma};
  const bool rigid = params_.reject_rigid;
  // weak() with weak_sigma 0 is all 255: written once, not computed per frame.
  const bool want_weak = weak_sigma > 0;
  if (!want_weak && !weak_all_set_) weak_.setTo(255);
  weak_all_set_ = !want_weak;
  uint8_t* zo = zrow_.data();
  std::fill(zo, zo + w, 0);
  if (params_.sustain_frames > 1) {
    zslot_ = (zslot_ + 1) % params_.sustain_frames;
    zframes_ = std::min(zframes_ + 1, params_.sustain_frames);
  }
  ztotal_ = 0;
  std::fill(bsum_.begin(), bsum_.end(), 0.0);
  std::fill(bchanged_.begin(), bchanged_.end(), 0);
  // Column sums: c0..c4 (the normal equations, summed per tested block), then r² and changed.
  float* acc = rrow_.data();
  const size_t wz = static_cast<size_t>(w);
  float* c5 = acc + 5 * wz;
  float* c6 = acc + 6 * wz;
  std::memset(c5, 0, 2 * wz * sizeof(float));
  int changed = 0;
  for (int y = 0; y < h; ++y) {
    uint8_t* so = strong_.ptr<uint8_t>(y);
    uint8_t* wo = weak_.ptr<uint8_t>(y);
    uint8_t* go = grow_.ptr<uint8_t>(y);
    if (y < ys || y > ye || xe < xs) {
      std::fill(so, so + w, 0);
      if (want_weak) std::fill(wo, wo + w, 0);
      std::fill(go, go + w, 0);
    } else {
      std::fill(so, so + xs, 0);
      std::fill(go, go + xs, 0);
      std::fill(so + xe + 1, so + w, 0);
      std::fill(go + xe + 1, go + w, 0);
      if (want_weak) {
        std::fill(wo, wo + xs, 0);
        std::fill(wo + xe + 1, wo + w, 0);
      }
      const int16_t* am = s_prev_.ptr<int16_t>(y - ny - 1) - nx;
      const int16_t* a0 = s_prev_.ptr<int16_t>(y - ny) - nx;
      const int16_t* ap = s_prev_.ptr<int16_t>(y - ny + 1) - nx;
      const int16_t* b0 = s_curr_.ptr<int16_t>(y);
      float* r2 = acc + kAcc * wz;
      float* s2 = r2 + wz;
      residual_floats(am, a0, ap, b0, r2, s2, xs, xe, fx, fy, g, nm, c5, c6);
      // z replaces this slot's oldest frame in the running sum; outside [xs, xe] z is 0.
      // (Without the sustained cue the ring is updated all the same and never read: set_params
      // clears it when sustain_frames changes.)
      uint8_t* old = zring_[zslot_].ptr<uint8_t>(y);
      uint16_t* sum = zsum_.ptr<uint16_t>(y);
      uint32_t zt = 0;
      changed += want_weak ? residual_masks(r2, s2, so, wo, go, old, sum, &zt, xs, xe, nm)
                           : residual_masks_no_weak(r2, s2, so, go, old, sum, &zt, xs, xe, nm);
      zt += ring_update(zo, old, sum, xs);
      zt += ring_update(zo, old + xe + 1, sum + xe + 1, w - 1 - xe);
      ztotal_ += zt;
    }
    if (y < ys || y > ye || xe < xs) {
      // Rows the shift leaves uncompared: z = 0.
      ztotal_ += ring_update(zo, zring_[zslot_].ptr<uint8_t>(y), zsum_.ptr<uint16_t>(y), w);
    }
    // Fold the column sums into blocks at the end of each block row.
    if (rigid && ((y + 1) % bs == 0 || y == h - 1)) {
      const int by = y / bs;
      float* bs_row = acc + static_cast<size_t>(kAcc + 2) * wz;  // bw_ <= w floats
      for (int k = 5; k < kAcc; ++k) {
        fold_blocks(acc + static_cast<size_t>(k) * wz, bs_row, w, bs, bw_);
        for (int bx = 0; bx < bw_; ++bx)
          bsum_[static_cast<size_t>((by * bw_ + bx) * kAcc + k)] = bs_row[bx];
      }
      std::memset(c5, 0, 2 * wz * sizeof(float));
      // The normal equations only of the blocks the test reads (their sums stay 0 elsewhere):
      // per column over the block's rows, then the columns left to right, in the order a
      // whole-row pass would add them (the same float sums).
      const int y0 = std::max(by * bs, ys), y1 = std::min(y, ye);
      for (int bx = 0; bx < bw_; ++bx) {
        const int b = by * bw_ + bx;
        if (!block_tested(b)) continue;
        const int bx0 = bx * bs, bn = std::min(bs, w - bx0);
        for (int k = 0; k < 5; ++k)
          std::memset(acc + static_cast<size_t>(k) * wz + bx0, 0,
                      static_cast<size_t>(bn) * sizeof(float));
        const int xb = std::max(bx0, xs), xbe = std::min(bx0 + bn - 1, xe);
        for (int yy = y0; yy <= y1 && xb <= xbe; ++yy) {
          rigid_terms(s_prev_.ptr<int16_t>(yy - ny - 1) - nx, s_prev_.ptr<int16_t>(yy - ny) - nx,
                      s_prev_.ptr<int16_t>(yy - ny + 1) - nx, s_curr_.ptr<int16_t>(yy), xb, xbe, fx,
                      fy, g, acc, acc + wz, acc + 2 * wz, acc + 3 * wz, acc + 4 * wz);
        }
        for (int k = 0; k < 5; ++k) {
          const float* col = acc + static_cast<size_t>(k) * wz;
          float sum = 0.f;
          for (int x = bx0; x < bx0 + bn; ++x) sum += col[x];
          bsum_[static_cast<size_t>(b * kAcc + k)] = sum;
        }
      }
    }
  }
  stats_.changed_pixels = changed;
}

// Seeds where the change, averaged over the ring's frames and a sustain_rows column, is well
// above the frame's mean: running column sums of zsum_, one pass.
void MotionCue::sustained_pass() {
  const int w = size_.width, h = size_.height, H = params_.sustain_rows, half = H / 2;
  const double mean_z = static_cast<double>(ztotal_) / (16.0 * static_cast<double>(size_.area()));
  stats_.mean_z = static_cast<float>(mean_z);
  stats_.sustained_pixels = 0;
  have_sust_ = zframes_ >= params_.sustain_frames;
  if (!have_sust_) return;  // a full ring first: no start-up bias
  const double thr = params_.sustain_factor * std::max(mean_z, 1.0) * 16.0 * zframes_ * H;
  const auto t = static_cast<uint32_t>(std::min(thr, 4.0e9));
  uint32_t* __restrict col = zcol_.data();
  std::fill(col, col + w, 0u);
  for (int y = 0; y < std::min(half, h); ++y) col_add(col, zsum_.ptr<uint16_t>(y), w);
  int added = 0;
  for (int y = 0; y < h; ++y) {
    if (y + half < h && y - half - 1 >= 0) {
      col_slide(col, zsum_.ptr<uint16_t>(y + half), zsum_.ptr<uint16_t>(y - half - 1), t,
                sust_.ptr<uint8_t>(y), w);
      continue;
    }
    if (y + half < h) col_add(col, zsum_.ptr<uint16_t>(y + half), w);
    if (y - half - 1 >= 0) col_sub(col, zsum_.ptr<uint16_t>(y - half - 1), w);
    col_threshold(col, t, sust_.ptr<uint8_t>(y), w);
  }
  // Noise that passes the mean test does so in small, compact clusters (about sustain_rows
  // tall: a column's worth); a falling stream gives long connected groups along the falling
  // direction.
  SeededComponents::MinExtent along;
  along.dx = along_[0];
  along.dy = along_[1];
  along.length = static_cast<float>(params_.sustain_min_length_px);
  components_.filter(sust_, sust_, params_.sustain_min_component_px, sust_, along);
  // Kept groups stay in sust_; clean() adds them after the hysteresis growth, so they do not
  // seed growth themselves (their column support already reaches beside a stream). Only the
  // rows that hold kept groups are read (sust_ is zero elsewhere).
  sust_kept_y0_ = components_.kept_first_row();
  sust_kept_y1_ = components_.kept_last_row();
  for (int y = sust_kept_y0_; y <= sust_kept_y1_; ++y)
    added += count_added(sust_.ptr<uint8_t>(y), strong_.ptr<uint8_t>(y), w);
  stats_.sustained_pixels = added;
}

// True when a group's summed structure tensor [gxx gxy; gxy gyy] is edge-dominated
// (λ2 < min_isotropy·λ1) with its dominant gradient direction e1 (the edges' normal) within 45°
// of the across-fall direction (ax, ay) (unit; zero: no direction known, any e1): the sides of a
// stream, not a rigid object whose motion its texture determines in 2D.
static bool edges_along_fall(double gxx, double gxy, double gyy, double ax, double ay,
                             double min_isotropy) {
  if (!(min_isotropy > 0)) return false;
  const double tr = gxx + gyy, det = gxx * gyy - gxy * gxy;
  const double disc = std::sqrt(std::max(tr * tr / 4 - det, 0.0));
  const double l1 = tr / 2 + disc, l2 = tr / 2 - disc;
  if (!(l1 > 0) || l2 >= min_isotropy * l1) return false;
  if (ax == 0 && ay == 0) return true;
  // e1 ∝ (gxy, l1 − gxx), or (l1 − gyy, gxy): the better conditioned of the two.
  double ex = gxy, ey = l1 - gxx;
  if (std::abs(l1 - gyy) > std::abs(l1 - gxx)) {
    ex = l1 - gyy;
    ey = gxy;
  }
  const double c = ex * ax + ey * ay;  // |e1·across| > cos 45°: 2c² > |e1|²
  return 2 * c * c > ex * ex + ey * ey;
}

// bcand_ per block: not tested (too little change), a rigid candidate, or tested with a change
// no single translation explains.
constexpr uint8_t kCandidate = 1, kTestedUnexplained = 2;

bool MotionCue::block_tested(int b) const {
  const int bs = params_.rigid_block_px, bx = b % bw_, by = b / bw_;
  const double* s = &bsum_[static_cast<size_t>(b * kAcc)];
  const double area = static_cast<double>(std::min(bs, size_.width - bx * bs)) *
                      std::min(bs, size_.height - by * bs);
  return !(s[6] < params_.rigid_min_changed * area) && s[5] > 0;
}

// True when a block next to the ring block (qx, qy) and two blocks from the group block
// (bx, by), i.e. beyond the ring, was tested and its change no translation explains either.
bool MotionCue::change_goes_on(int bx, int by, int qx, int qy) const {
  for (int ny = std::max(qy - 1, 0); ny <= std::min(qy + 1, bh_ - 1); ++ny) {
    for (int nx = std::max(qx - 1, 0); nx <= std::min(qx + 1, bw_ - 1); ++nx) {
      if (std::max(std::abs(nx - bx), std::abs(ny - by)) == 2 &&
          bcand_[static_cast<size_t>(ny * bw_ + nx)] == kTestedUnexplained)
        return true;
    }
  }
  return false;
}

void MotionCue::decide_rigid() {
  const int nb = bw_ * bh_;
  const int bs = params_.rigid_block_px;
  for (int b = 0; b < nb; ++b) {
    if (bhold_[static_cast<size_t>(b)] > 0) --bhold_[static_cast<size_t>(b)];
    const double* s = &bsum_[static_cast<size_t>(b * kAcc)];
    bcand_[static_cast<size_t>(b)] = 0;
    if (!block_tested(b)) continue;
    bcand_[static_cast<size_t>(b)] = kTestedUnexplained;
    // Explained energy bᵀ M⁻¹ b by eigen-decomposition (an edge alone explains its normal motion).
    const double mxx = s[0], mxy = s[1], myy = s[2], bx_ = s[3], by_ = s[4];
    const double tr = mxx + myy, det = mxx * myy - mxy * mxy;
    const double disc = std::sqrt(std::max(tr * tr / 4 - det, 0.0));
    const double l1 = tr / 2 + disc, l2 = tr / 2 - disc;
    if (!(l1 > 0)) continue;
    double e1x = mxy, e1y = l1 - mxx;
    if (std::abs(e1x) + std::abs(e1y) < 1e-12 * (l1 + 1)) {
      e1x = 1;
      e1y = 0;
    }
    const double n1 = std::hypot(e1x, e1y);
    e1x /= n1;
    e1y /= n1;
    const double p1 = bx_ * e1x + by_ * e1y, p2 = -bx_ * e1y + by_ * e1x;
    double explained = p1 * p1 / l1;
    if (l2 > 1e-3 * l1) explained += p2 * p2 / l2;
    if (explained >= params_.rigid_explained * s[5]) bcand_[static_cast<size_t>(b)] = kCandidate;
  }
  // Connected groups of candidate blocks; wide ones are rigid objects.
  std::fill(blabel_.begin(), blabel_.end(), -1);
  const float dn = std::hypot(down_[0], down_[1]);
  const double px = dn > 0 ? -down_[1] / dn : 0, py = dn > 0 ? down_[0] / dn : 0;
  int rigid_blocks = 0;
  for (int b0 = 0; b0 < nb; ++b0) {
    if (bcand_[static_cast<size_t>(b0)] != kCandidate || blabel_[static_cast<size_t>(b0)] >= 0)
      continue;
    int top = 0, count = 0;
    bstack_[static_cast<size_t>(top++)] = b0;
    blabel_[static_cast<size_t>(b0)] = b0;
    double pmin = 1e30, pmax = -1e30;
    double gxx = 0, gxy = 0, gyy = 0;  // the group's Σ∇∇ᵀ: the normal equations of its translation
    int xmin = bw_, xmax = -1, ymin = bh_, ymax = -1;
    // DFS; visited blocks are written behind the stack top so the group can be replayed.
    int visited_end = 0;
    while (top > visited_end) {
      const int b = bstack_[static_cast<size_t>(visited_end++)];
      ++count;
      const double* sb = &bsum_[static_cast<size_t>(b * kAcc)];
      gxx += sb[0];
      gxy += sb[1];
      gyy += sb[2];
      const int bx = b % bw_, by = b / bw_;
      const double cx = (bx + 0.5) * bs, cy = (by + 0.5) * bs;
      const double pr = cx * px + cy * py;
      pmin = std::min(pmin, pr);
      pmax = std::max(pmax, pr);
      xmin = std::min(xmin, bx);
      xmax = std::max(xmax, bx);
      ymin = std::min(ymin, by);
      ymax = std::max(ymax, by);
      for (int oy = -1; oy <= 1; ++oy) {
        for (int ox = -1; ox <= 1; ++ox) {
          const int qx = bx + ox, qy = by + oy;
          if (qx < 0 || qy < 0 || qx >= bw_ || qy >= bh_) continue;
          const int q = qy * bw_ + qx;
          if (bcand_[static_cast<size_t>(q)] != kCandidate || blabel_[static_cast<size_t>(q)] >= 0)
            continue;
          blabel_[static_cast<size_t>(q)] = b0;
          bstack_[static_cast<size_t>(top++)] = q;
        }
      }
    }
    const double extent =
        dn > 0 ? pmax - pmin + bs
               : std::min(xmax - xmin + 1, ymax - ymin + 1) * static_cast<double>(bs);
    if (extent < params_.rigid_min_extent_px) continue;
    if (edges_along_fall(gxx, gxy, gyy, px, py, params_.rigid_min_isotropy)) continue;
    // The group's extent across the fall per along-fall slice (one block deep): a rigid object
    // is wide in its slices, a stream hanging from it (explained by one translation where it
    // moves sideways with the container) is a thin tail below it, and is not held.
    const bool sliced = dn > 0 && params_.rigid_slice_test;
    const double ax = dn > 0 ? down_[0] / dn : 0, ay = dn > 0 ? down_[1] / dn : 0;
    int s0 = 0;
    if (sliced) {
      double amin = 1e30;
      for (int i = 0; i < top; ++i) {
        const int b = bstack_[static_cast<size_t>(i)];
        amin = std::min(amin, ((b % bw_ + 0.5) * ax + (b / bw_ + 0.5) * ay));
      }
      s0 = static_cast<int>(std::floor(amin));
      std::fill(slice_lo_.begin(), slice_lo_.end(), 1e30f);
      std::fill(slice_hi_.begin(), slice_hi_.end(), -1e30f);
      for (int i = 0; i < top; ++i) {
        const int b = bstack_[static_cast<size_t>(i)];
        const double bxc = b % bw_ + 0.5, byc = b / bw_ + 0.5;
        const size_t k = static_cast<size_t>(
            std::min<int>(static_cast<int>(std::floor(bxc * ax + byc * ay)) - s0,
                          static_cast<int>(slice_lo_.size()) - 1));
        const float pr = static_cast<float>(bxc * px + byc * py);
        slice_lo_[k] = std::min(slice_lo_[k], pr);
        slice_hi_[k] = std::max(slice_hi_[k], pr);
      }
    }
    // Hold the group and a one-block ring around it: blocks on its outline changed too little
    // to be tested, or changed in a way one translation does not explain (occlusion of the
    // background), but belong to the same object. Except where such a ring block's change goes
    // on beyond it, away from the object (the next block outwards changed so too): that is
    // something else changing beside the object, a stream hanging from its spout, and it is
    // not held.
    for (int i = 0; i < top; ++i) {
      const int b = bstack_[static_cast<size_t>(i)];
      const int bx = b % bw_, by = b / bw_;
      if (sliced) {
        const size_t k = static_cast<size_t>(
            std::min<int>(static_cast<int>(std::floor((bx + 0.5) * ax + (by + 0.5) * ay)) - s0,
                          static_cast<int>(slice_lo_.size()) - 1));
        if ((slice_hi_[k] - slice_lo_[k] + 1) * bs < params_.rigid_min_extent_px) continue;
      }
      for (int oy = -1; oy <= 1; ++oy) {
        for (int ox = -1; ox <= 1; ++ox) {
          const int qx = bx + ox, qy = by + oy;
          if (qx < 0 || qy < 0 || qx >= bw_ || qy >= bh_) continue;
          if (bcand_[static_cast<size_t>(qy * bw_ + qx)] == kTestedUnexplained &&
              change_goes_on(bx, by, qx, qy))
            continue;
          bhold_[static_cast<size_t>(qy * bw_ + qx)] = params_.rigid_hold_frames + 1;
        }
      }
    }
    rigid_blocks += count;
  }
  stats_.rigid_blocks = rigid_blocks;
}

bool MotionCue::process(const cv::Mat& gray, float weak_sigma) {
  if (gray.empty() || gray.type() != CV_8UC1 || gray.size() != size_) {
    throw InputError("MotionCue", "frame must be CV_8UC1 of " + std::to_string(size_.width) + "x" +
                                      std::to_string(size_.height));
  }
  cv::swap(s_prev_, s_curr_);
  cv::swap(half_prev_, half_curr_);
  cv::swap(quarter_prev_, quarter_curr_);
  smooth(gray, s_curr_);
  build_pyramid(gray);
  if (!have_prev_) {
    have_prev_ = true;
    return false;
  }
  estimate_global();
  fit_noise();
  residual_pass(weak_sigma);
  if (params_.sustain_frames > 1) sustained_pass();
  if (params_.reject_rigid) {
    decide_rigid();
  } else {
    stats_.rigid_blocks = 0;
  }
  stats_.shift_px = {static_cast<float>(dx_), static_cast<float>(dy_)};
  stats_.gain = static_cast<float>(gain_);
  stats_.noise_a = static_cast<float>(na_);
  stats_.noise_b = static_cast<float>(nb_);
  stats_.noise_c = static_cast<float>(nc_);
  return true;
}

// Hysteresis: the 8-connected components of (seeds ∪ grow) that contain a seed, without those
// smaller than min_component_px. A thin stream is a chain of pixels a little above the noise
// with a few clearly above it; noise rarely chains.
void MotionCue::grow_components(const cv::Mat& seeds, cv::Mat& mask) {
  components_.filter(seeds, grow_, params_.min_component_px, mask);
}

void MotionCue::drop_stale_sustained(cv::Mat& mask, int frames) {
  if (!have_sust_ || params_.sustain_frames <= 1 || frames >= params_.sustain_frames ||
      sust_y1_ < sust_y0_)
    return;
  const int w = size_.width, h = size_.height, H = params_.sustain_rows, half = H / 2;
  const int n = std::clamp(frames, 0, zframes_);
  // The sustained test's threshold (sustained_pass) for n frames instead of the ring's.
  const double mean_z = static_cast<double>(ztotal_) / (16.0 * static_cast<double>(size_.area()));
  const auto t = static_cast<uint32_t>(
      std::min(params_.sustain_factor * std::max(mean_z, 1.0) * 16.0 * n * H, 4.0e9));
  // Running column sums of the newest n frames' z over [y - half, y + half] (as sustained_pass),
  // on the rows that hold sustained-only pixels.
  uint32_t* __restrict col = zcol_.data();
  std::fill(col, col + w, 0u);
  auto slot = [&](int k) -> const cv::Mat& {
    return zring_[(zslot_ - k + params_.sustain_frames) % params_.sustain_frames];
  };
  const int y0 = sust_y0_, y1 = sust_y1_;
  for (int k = 0; k < n; ++k)
    for (int y = std::max(0, y0 - half); y < std::min(h, y0 + half); ++y)
      col_add_u8(col, slot(k).ptr<uint8_t>(y), w);
  for (int y = y0; y <= y1; ++y) {
    for (int k = 0; k < n; ++k) {
      if (y + half < h) col_add_u8(col, slot(k).ptr<uint8_t>(y + half), w);
      if (y - half - 1 >= 0 && y - half - 1 >= y0 - half)
        col_sub_u8(col, slot(k).ptr<uint8_t>(y - half - 1), w);
    }
    drop_row_below(mask.ptr<uint8_t>(y), sust_.ptr<uint8_t>(y), col, t, w);
  }
}

void MotionCue::clean(cv::Mat& mask) { clean(mask, mask); }

void MotionCue::clean(const cv::Mat& src, cv::Mat& mask) {
  const int w = size_.width, h = size_.height;
  if (params_.grow_sigma > 0) {
    grow_components(src, mask);
  } else {
    const int r = params_.open_height / 2;
    if (r > 0) {
      morph_.erode(src, mask, 0, r);
      morph_.dilate(mask, mask, 0, r);
    } else if (src.data != mask.data) {
      src.copyTo(mask);
    }
  }
  sust_y0_ = h;
  sust_y1_ = -1;
  if (have_sust_ && params_.sustain_frames > 1) {
    // sust_ keeps only the pixels it adds (drop_stale_sustained), and their rows. Rows without
    // kept groups add nothing (and sust_ stays zero there).
    for (int y = sust_kept_y0_; y <= sust_kept_y1_; ++y) {
      if (add_sustained_row(mask.ptr<uint8_t>(y), sust_.ptr<uint8_t>(y), w)) {
        sust_y0_ = std::min(sust_y0_, y);
        sust_y1_ = y;
      }
    }
  }
  const int m = margin_;
  for (int y = 0; y < h; ++y) {
    uint8_t* o = mask.ptr<uint8_t>(y);
    if (y < m || y >= h - m) {
      std::fill(o, o + w, 0);
      continue;
    }
    std::fill(o, o + std::min(m, w), 0);
    std::fill(o + std::max(w - m, 0), o + w, 0);
  }
  if (!params_.reject_rigid) return;
  const int bs = params_.rigid_block_px;
  for (int by = 0; by < bh_; ++by) {
    for (int bx = 0; bx < bw_; ++bx) {
      if (bhold_[static_cast<size_t>(by * bw_ + bx)] <= 0) continue;
      const int x0 = bx * bs, x1 = std::min(w, x0 + bs);
      for (int y = by * bs; y < std::min(h, (by + 1) * bs); ++y) {
        uint8_t* o = mask.ptr<uint8_t>(y);
        std::fill(o + x0, o + x1, 0);
      }
    }
  }
}

}  // namespace stereoflow
