#include "daemon/core/flow_stereo.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "daemon/core/disparity_range.hpp"
#include "daemon/core/input_error.hpp"

namespace stereoflow {

namespace {

// Bits of `b` moved up by k pixels (bit u of the result is pixel u - k of b), word w only.
inline uint64_t shifted_word(const uint64_t* b, int words, int w, int q, int r) {
  uint64_t x = 0;
  const int lo = w - q;
  if (lo >= 0 && lo < words) x = b[lo] << r;
  if (r != 0 && lo - 1 >= 0 && lo - 1 < words) x |= b[lo - 1] >> (64 - r);
  return x;
}

// First and last non-zero word of a packed row; false when the row is empty.
inline bool active_words(const uint64_t* bits, int words, int& first, int& last) {
  first = 0;
  while (first < words && bits[first] == 0) ++first;
  if (first == words) return false;
  last = words - 1;
  while (bits[last] == 0) --last;
  return true;
}

void check_image(const cv::Mat& m, const cv::Size& size, const char* where, bool allow_empty) {
  if (allow_empty && m.empty()) return;
  if (m.type() != CV_8UC1 || m.size() != size)
    throw InputError(where, "expected a CV_8UC1 image of " + std::to_string(size.width) + "x" +
                                std::to_string(size.height) + ", got type " +
                                std::to_string(m.type()) + " " + std::to_string(m.cols) + "x" +
                                std::to_string(m.rows));
}

constexpr int kMaxEdgeSearch = 8;

// Horizontal central difference I(x+1) - I(x-1) of `g` at column x, summed over rows v-1..v+1
// (clamped to the image): the stream's outline is near-vertical, noise is not.
inline int gradient3(const cv::Mat& g, int v, int x) {
  int s = 0;
  for (int dv = -1; dv <= 1; ++dv) {
    const uint8_t* p = g.ptr<uint8_t>(std::clamp(v + dv, 0, g.rows - 1));
    s += static_cast<int>(p[x + 1]) - static_cast<int>(p[x - 1]);
  }
  return s;
}

// The strongest edge of polarity `pol` (+1 rising, -1 falling; 0: either, and `pol` is set to
// the one found) within [x0 - m, x0 + m] of row v: its sub-pixel position (parabola vertex)
// and strength pol * gradient. False when the window leaves the image or holds no local
// maximum of that polarity.
bool find_edge(const cv::Mat& g, int v, int x0, int m, int& pol, double& pos, int& strength) {
  const int lo = x0 - m - 1, hi = x0 + m + 1;  // gradients evaluated at lo..hi
  if (lo - 1 < 0 || hi + 1 > g.cols - 1) return false;
  int gr[2 * kMaxEdgeSearch + 3];
  for (int x = lo; x <= hi; ++x) gr[x - lo] = gradient3(g, v, x);
  int best = 0, i_best = -1;
  for (int i = 1; i <= hi - lo - 1; ++i) {
    const int y = pol == 0 ? std::abs(gr[i]) : pol * gr[i];
    if (y > best) {
      best = y;
      i_best = i;
    }
  }
  if (i_best < 0) return false;
  if (pol == 0) pol = gr[i_best] > 0 ? 1 : -1;
  const double ym = pol * gr[i_best - 1], y0 = best, yp = pol * gr[i_best + 1];
  if (ym > y0 || yp > y0) return false;
  const double den = ym - 2.0 * y0 + yp;
  const double off = den < 0 ? std::clamp(0.5 * (ym - yp) / den, -0.5, 0.5) : 0.0;
  pos = lo + i_best + off;
  strength = best;
  return true;
}

}  // namespace

FlowStereo::FlowStereo(const Rectifier& rect, const Params& p) : rect_(rect), params_(p) {
  configure();
}

void FlowStereo::set_params(const Params& p) {
  const Params old = params_;
  params_ = p;
  try {
    configure();
  } catch (...) {
    params_ = old;
    configure();
    throw;
  }
}

void FlowStereo::configure() {
  const Params& p = params_;
  size_ = rect_.size();
  if (size_.width <= 0 || size_.height <= 0)
    throw InputError("flow_stereo", "rectifier has an empty image size");
  if (p.row_step < 1) throw InputError("flow_stereo.row_step", "must be >= 1");
  if (p.match_threshold < 1) throw InputError("flow_stereo.match_threshold", "must be >= 1");
  if (!(p.exist_threshold >= 0.f && p.exist_threshold < 1.f))
    throw InputError("flow_stereo.exist_threshold", "must be in [0, 1)");
  if (p.edge_search_px < 1 || p.edge_search_px > kMaxEdgeSearch)
    throw InputError("flow_stereo.edge_search_px",
                     "must be in [1, " + std::to_string(kMaxEdgeSearch) + "]");
  if (p.edge_min_gradient < 1) throw InputError("flow_stereo.edge_min_gradient", "must be >= 1");
  if (p.edge_support_rows < 0) throw InputError("flow_stereo.edge_support_rows", "must be >= 0");
  if (p.skew_track_px < 1 || p.skew_track_px > kMaxEdgeSearch)
    throw InputError("flow_stereo.skew_track_px",
                     "must be in [1, " + std::to_string(kMaxEdgeSearch) + "]");
  if (!(p.edge_max_step_px > 0.f && p.edge_max_step_px <= 8.f))
    throw InputError("flow_stereo.edge_max_step_px", "must be in (0, 8]");
  const cv::Matx34d& P2 = rect_.P2();
  if (std::abs(P2(0, 3)) < 1e-12 || std::abs(P2(1, 3)) > 1e-9 * std::abs(P2(0, 3)))
    throw InputError("flow_stereo",
                     "the rig is not rectified horizontally (vertical stereo is "
                     "not supported)");
  // stereoRectify with CALIB_ZERO_DISPARITY gives P2(0,3) = -f B: negative when the right
  // camera is on the +x side of the left one, so that points in front have u_left > u_right.
  // A rig listed the other way round has P2(0,3) > 0 and negative disparities in front; we
  // search the mirrored shift instead of rejecting it.
  sign_ = P2(0, 3) < 0 ? 1 : -1;
  const double fb = std::abs(rect_.focal_px() * rect_.baseline_m());
  const int max_mag = size_.width - 1;
  if (p.d_min_px >= 0) {
    d_lo_ = p.d_min_px;
  } else {
    d_lo_ = std::max(1, disparity_of_far_limit(fb, p.max_depth_m, "flow_stereo.max_depth_m"));
  }
  if (p.d_max_px >= 0) {
    d_hi_ = p.d_max_px;
  } else {
    d_hi_ = disparity_of_near_limit(fb, p.min_depth_m, "flow_stereo.min_depth_m");
    if (p.d_min_px < 0 && !(p.min_depth_m < p.max_depth_m))
      throw InputError("flow_stereo.min_depth_m", "must be less than max_depth_m");
  }
  d_hi_ = std::min(d_hi_, max_mag);
  if (d_lo_ > d_hi_)
    throw InputError("flow_stereo.d_min_px", "disparity range [" + std::to_string(d_lo_) + ", " +
                                                 std::to_string(d_hi_) +
                                                 "] px is empty for this image width");
  k_lo_ = std::max(0, d_lo_ - 1);
  k_hi_ = std::min(max_mag, d_hi_ + 1);
  words_ = (size_.width + 63) / 64;
  exist_u8_ = static_cast<int>(std::floor(p.exist_threshold * 255.f));
  bits_a_.assign(words_, 0);
  bits_b_.assign(words_, 0);
  bits_full_.assign(words_, 0);
  row_a_.assign(static_cast<size_t>(words_) * 64, 0);
  row_b_.assign(static_cast<size_t>(words_) * 64, 0);
  score_.assign(k_hi_ - k_lo_ + 1, 0);
  count_.assign(k_hi_ - k_lo_ + 1, 0);
  const int blocks = (size_.height + p.row_step - 1) / p.row_step;
  block_disparity_.assign(blocks, std::numeric_limits<float>::quiet_NaN());
  // A row of a block has at most width / 2 + 1 runs.
  refined_.clear();
  refined_.reserve(static_cast<size_t>(p.row_step) * static_cast<size_t>(size_.width / 2 + 1));
  support_.clear();
  support_.reserve(static_cast<size_t>(size_.height) * static_cast<size_t>(size_.width));
  row_near_.assign(size_.height, 0);
}

namespace {
// The index of the first set (want = true) or clear bit at or after p, or n * 64.
int next_bit(const uint64_t* bits, int n, int p, bool want) {
  int w = p >> 6;
  if (w >= n) return n * 64;
  uint64_t x = (want ? bits[w] : ~bits[w]) & (~uint64_t{0} << (p & 63));
  while (x == 0) {
    if (++w == n) return n * 64;
    x = want ? bits[w] : ~bits[w];
  }
  return w * 64 + std::countr_zero(x);
}
// Bits [p, q) of a row: a mask per word.
uint64_t range_mask(int w, int p, int q) {
  const int lo = std::max(p - w * 64, 0), hi = std::min(q - w * 64, 64);
  if (hi <= lo) return 0;
  const uint64_t top = hi == 64 ? ~uint64_t{0} : (uint64_t{1} << hi) - 1;
  return top & (~uint64_t{0} << lo);
}
}  // namespace

// seed := the runs of `full` that hold a seed bit (seed is a subset of full).
void FlowStereo::whole_runs(const uint64_t* full, uint64_t* seed, int words) {
  const int n = words * 64;
  for (int p = next_bit(seed, words, 0, true); p < n;) {
    // The run of full around seed bit p: [a, b).
    int a = p;
    while (a > 0 && ((full[(a - 1) >> 6] >> ((a - 1) & 63)) & 1) != 0) --a;
    const int b = next_bit(full, words, p, false);
    for (int w = a >> 6; w <= std::min((b - 1) >> 6, words - 1); ++w)
      seed[w] |= range_mask(w, a, b);
    p = next_bit(seed, words, b, true);
  }
}

void FlowStereo::pack_row(const uint8_t* img, const uint8_t* roi, int threshold,
                          uint64_t* bits) const {
  const int width = size_.width;
  std::fill(bits, bits + words_, 0);
  if (threshold >= 255) return;
  int u = 0;
#if defined(__SSE2__)
  // Unsigned x > t  <=>  max(x, t + 1) == x.
  const __m128i t1 = _mm_set1_epi8(static_cast<char>(threshold + 1));
  const __m128i zero = _mm_setzero_si128();
  for (; u + 16 <= width; u += 16) {
    const __m128i x = _mm_loadu_si128(reinterpret_cast<const __m128i*>(img + u));
    __m128i on = _mm_cmpeq_epi8(_mm_max_epu8(x, t1), x);
    if (roi != nullptr) {
      const __m128i r = _mm_loadu_si128(reinterpret_cast<const __m128i*>(roi + u));
      on = _mm_andnot_si128(_mm_cmpeq_epi8(r, zero), on);
    }
    const auto m = static_cast<uint64_t>(static_cast<uint16_t>(_mm_movemask_epi8(on)));
    bits[u >> 6] |= m << (u & 63);
  }
#endif
  for (; u < width; ++u) {
    if (img[u] > threshold && (roi == nullptr || roi[u] != 0))
      bits[u >> 6] |= uint64_t{1} << (u & 63);
  }
}

void FlowStereo::correlate_binary_row(int v, const cv::Mat& L, const cv::Mat& R,
                                      const cv::Mat& roiL, const cv::Mat& roiR) {
  // a is the image whose pixel u pairs with pixel u - k of b (k >= 0).
  const cv::Mat& A = sign_ > 0 ? L : R;
  const cv::Mat& B = sign_ > 0 ? R : L;
  const cv::Mat& rA = sign_ > 0 ? roiL : roiR;
  const cv::Mat& rB = sign_ > 0 ? roiR : roiL;
  pack_row(A.ptr<uint8_t>(v), rA.empty() ? nullptr : rA.ptr<uint8_t>(v), 0, bits_a_.data());
  pack_row(B.ptr<uint8_t>(v), rB.empty() ? nullptr : rB.ptr<uint8_t>(v), 0, bits_b_.data());
  int a0, a1, b0, b1;
  if (!active_words(bits_a_.data(), words_, a0, a1) ||
      !active_words(bits_b_.data(), words_, b0, b1))
    return;
  const uint64_t* a = bits_a_.data();
  const uint64_t* b = bits_b_.data();
  for (int k = k_lo_; k <= k_hi_; ++k) {
    const int q = k >> 6, r = k & 63;
    const int w0 = std::max(a0, b0 + q);
    const int w1 = std::min({a1, b1 + q + (r != 0 ? 1 : 0), words_ - 1});
    int c = 0;
    for (int w = w0; w <= w1; ++w) c += std::popcount(a[w] & shifted_word(b, words_, w, q, r));
    score_[k - k_lo_] += c;
    count_[k - k_lo_] += c;
  }
}

void FlowStereo::correlate_weighted_row(int v, const cv::Mat& L, const cv::Mat& R,
                                        const cv::Mat& roiL, const cv::Mat& roiR) {
  const cv::Mat& A = sign_ > 0 ? L : R;
  const cv::Mat& B = sign_ > 0 ? R : L;
  const cv::Mat& rA = sign_ > 0 ? roiL : roiR;
  const cv::Mat& rB = sign_ > 0 ? roiR : roiL;
  const uint8_t* pa = A.ptr<uint8_t>(v);
  const uint8_t* pb = B.ptr<uint8_t>(v);
  const uint8_t* ra = rA.empty() ? nullptr : rA.ptr<uint8_t>(v);
  const uint8_t* rb = rB.empty() ? nullptr : rB.ptr<uint8_t>(v);
  // The packed rows find the (usually narrow) active span cheaply; only that span is copied.
  pack_row(pa, ra, 0, bits_a_.data());
  pack_row(pb, rb, 0, bits_b_.data());
  int a0, a1, b0, b1;
  if (!active_words(bits_a_.data(), words_, a0, a1) ||
      !active_words(bits_b_.data(), words_, b0, b1))
    return;
  const int la = a0 * 64 + std::countr_zero(bits_a_[a0]);
  const int lb = a1 * 64 + 63 - std::countl_zero(bits_a_[a1]);
  const int ba = b0 * 64 + std::countr_zero(bits_b_[b0]);
  const int bb = b1 * 64 + 63 - std::countl_zero(bits_b_[b1]);
  uint8_t* xa = row_a_.data();
  uint8_t* xb = row_b_.data();
  for (int u = la; u <= lb; ++u) xa[u] = (ra == nullptr || ra[u] != 0) ? pa[u] : 0;
  for (int u = ba; u <= bb; ++u) xb[u] = (rb == nullptr || rb[u] != 0) ? pb[u] : 0;
  for (int k = k_lo_; k <= k_hi_; ++k) {
    const int u0 = std::max(la, ba + k);
    const int u1 = std::min(lb, bb + k);
    int s = 0, c = 0;
    const uint8_t* yb = xb - k;
    for (int u = u0; u <= u1; ++u) {
      const int m = std::min(xa[u], yb[u]);
      s += m;
      c += m > 0 ? 1 : 0;
    }
    score_[k - k_lo_] += s;
    count_[k - k_lo_] += c;
  }
}

bool FlowStereo::pick_disparity(float& d_star) const {
  const int i_lo = d_lo_ - k_lo_;
  const int i_hi = d_hi_ - k_lo_;
  int best = -1, i0 = -1;
  for (int i = i_lo; i <= i_hi; ++i) {
    if (score_[i] > best) {
      best = score_[i];
      i0 = i;
    }
  }
  if (i0 < 0 || best <= 0) return false;
  int i1 = i0;
  while (i1 + 1 <= i_hi && score_[i1 + 1] == best) ++i1;
  if (params_.tie_break == TieBreak::kFirst) i1 = i0;
  const int i_int = i0 + (i1 - i0) / 2;
  if (count_[i_int] < params_.match_threshold) return false;
  double k = k_lo_ + 0.5 * (i0 + i1);
  if (!params_.subpixel) {
    k = k_lo_ + i_int;
  } else if (i0 - 1 >= 0 && i1 + 1 < static_cast<int>(score_.size())) {
    // Neighbours just outside the run; if either is as high the peak continues beyond the
    // search range and no sub-pixel position can be read from it.
    const double sl = score_[i0 - 1], sr = score_[i1 + 1], c0 = best;
    if (sl < c0 && sr < c0) {
      double off = 0;
      if (params_.subpixel_fit == SubpixelFit::kParabola) {
        off = (sl - sr) / (2.0 * (sl - 2.0 * c0 + sr));
      } else {
        off = (sr - sl) / (2.0 * (c0 - std::min(sl, sr)));
      }
      k += std::clamp(off, -0.5, 0.5);
    }
  }
  d_star = static_cast<float>(sign_ * k);
  return true;
}

float FlowStereo::refine_run(int v, int first, int last, int k, float k_star) const {
  const cv::Mat& A = *gray_a_;
  const cv::Mat& B = *gray_b_;
  const int m = params_.edge_search_px;
  const int min_g = params_.edge_min_gradient;
  double d[2] = {0, 0};
  int n = 0;
  for (const int x : {first, last}) {
    int pol = 0, sa = 0, sb = 0;
    double pa = 0, pb = 0;
    if (!find_edge(A, v, x, m, pol, pa, sa) || sa < min_g) continue;
    if (!find_edge(B, v, x - k, m, pol, pb, sb) || sb < min_g) continue;
    if (sa > 2 * sb || sb > 2 * sa) continue;  // not the same outline in both images
    if (std::abs(pa - pb - k_star) > params_.edge_max_step_px) continue;
    // d* comes from the same two exposures, so the step is tested before this.
    if (prev_right_ != nullptr) {
      // The right edge at the left capture time: found again in the right camera's previous
      // frame, it moved (pr - pq) in prev_dt_s_.
      double& pr = sign_ > 0 ? pb : pa;
      const int sr = sign_ > 0 ? sb : sa;
      int pol_q = pol, sq = 0;
      double pq = 0;
      if (find_edge(*prev_right_, v, static_cast<int>(std::lround(pr)), params_.skew_track_px,
                    pol_q, pq, sq) &&
          sq >= min_g && sq <= 2 * sr && sr <= 2 * sq)
        pr += (pr - pq) * (to_left_s_ / prev_dt_s_);
    }
    d[n++] = pa - pb;
  }
  const float none = std::numeric_limits<float>::quiet_NaN();
  if (n == 0) return none;
  if (n == 2) {
    if (std::abs(d[0] - d[1]) > 1.0) return none;
    return static_cast<float>(0.5 * (d[0] + d[1]));
  }
  return static_cast<float>(d[0]);
}

void FlowStereo::fill_unmatched(StereoMatches& out, size_t from, float d_star) {
  refined_.clear();
  for (size_t i = from; i < out.size(); ++i)
    if (!std::isnan(out[i].disparity)) refined_.push_back(out[i].disparity);
  float fill = d_star;
  if (!refined_.empty()) {
    const auto mid = refined_.begin() + static_cast<std::ptrdiff_t>(refined_.size() / 2);
    std::nth_element(refined_.begin(), mid, refined_.end());
    fill = *mid;
  }
  for (size_t i = from; i < out.size(); ++i)
    if (std::isnan(out[i].disparity)) out[i].disparity = fill;
}

void FlowStereo::drop_isolated(StereoMatches& out) {
  const int H = size_.height;
  const int far = H + 1;
  std::fill(row_near_.begin(), row_near_.end(), far);
  for (size_t i = 0; i < out.size(); ++i)
    if (support_[i] != 0) row_near_[static_cast<int>(out[i].v)] = 0;
  for (int v = 1; v < H; ++v) row_near_[v] = std::min(row_near_[v], row_near_[v - 1] + 1);
  for (int v = H - 2; v >= 0; --v) row_near_[v] = std::min(row_near_[v], row_near_[v + 1] + 1);
  size_t j = 0;
  for (size_t i = 0; i < out.size(); ++i)
    if (support_[i] != 0 || row_near_[static_cast<int>(out[i].v)] <= params_.edge_support_rows)
      out[j++] = out[i];
  out.resize(j);
}

bool FlowStereo::has_vacated_motion(const cv::Mat& recent, int v0, int v1) const {
  for (int v = v0; v < v1; ++v)
    if (std::memchr(recent.ptr<uint8_t>(v), kVacatedMotion, static_cast<size_t>(size_.width)) !=
        nullptr)
      return true;
  return false;
}

void FlowStereo::emit_matches(int v, float d_star, const cv::Mat& L, int threshold_l,
                              const cv::Mat& R, int threshold_r, const cv::Mat& roiL,
                              const cv::Mat& roiR, StereoMatches& out) {
  const cv::Mat& A = sign_ > 0 ? L : R;
  const cv::Mat& B = sign_ > 0 ? R : L;
  const cv::Mat& rA = sign_ > 0 ? roiL : roiR;
  const cv::Mat& rB = sign_ > 0 ? roiR : roiL;
  const int tA = sign_ > 0 ? threshold_l : threshold_r;
  const int tB = sign_ > 0 ? threshold_r : threshold_l;
  pack_row(A.ptr<uint8_t>(v), rA.empty() ? nullptr : rA.ptr<uint8_t>(v), tA, bits_a_.data());
  pack_row(B.ptr<uint8_t>(v), rB.empty() ? nullptr : rB.ptr<uint8_t>(v), tB, bits_b_.data());
  if (params_.roi_whole_runs) {
    if (!rA.empty()) {
      pack_row(A.ptr<uint8_t>(v), nullptr, tA, bits_full_.data());
      whole_runs(bits_full_.data(), bits_a_.data(), words_);
    }
    if (!rB.empty()) {
      pack_row(B.ptr<uint8_t>(v), nullptr, tB, bits_full_.data());
      whole_runs(bits_full_.data(), bits_b_.data(), words_);
    }
  }
  // The right pixel of left pixel u is the nearest pixel to u - d*.
  const int k = static_cast<int>(std::lround(std::abs(d_star)));
  const int q = k >> 6, r = k & 63;
  const float fv = static_cast<float>(v);
  const bool runs = params_.points_at_run_centres;
  int run_first = -2, run_last = -2;  // the open run of matching pixels (runs mode)
  auto close_run = [&] {
    if (run_first < 0) return;
    const float c = 0.5f * static_cast<float>(run_first + run_last);
    float d = d_star;
    if (gray_a_ != nullptr) {
      const float kr = refine_run(v, run_first, run_last, k, std::abs(d_star));
      if (!std::isnan(kr)) {
        d = static_cast<float>(sign_) * kr;
      } else if (params_.edge_unmatched == EdgeUnmatched::kDrop) {
        return;
      } else if (params_.edge_unmatched == EdgeUnmatched::kBlockMedian) {
        d = kr;  // NaN: filled in by process() once the block's runs are known
      }
      support_.push_back(std::isnan(kr) ? 0 : 1);
    }
    out.push_back(StereoMatch{sign_ > 0 ? c : c - static_cast<float>(k), fv, d});
  };
  for (int w = 0; w < words_; ++w) {
    uint64_t x = bits_a_[w];
    if (x == 0) continue;
    x &= shifted_word(bits_b_.data(), words_, w, q, r);
    while (x != 0) {
      const int p = w * 64 + std::countr_zero(x);
      x &= x - 1;
      if (runs) {
        if (p != run_last + 1) {
          close_run();
          run_first = p;
        }
        run_last = p;
        continue;
      }
      const int u = sign_ > 0 ? p : p - k;  // right-image order is left order shifted: sorted
      out.push_back(StereoMatch{static_cast<float>(u), fv, d_star});
    }
  }
  if (runs) close_run();
}

void FlowStereo::process(const FlowImage& left, const FlowImage& right, const cv::Mat& roi_left,
                         const cv::Mat& roi_right, StereoMatches& out) {
  check_image(left.flow, size_, "flow_stereo: left flow image", false);
  check_image(right.flow, size_, "flow_stereo: right flow image", false);
  check_image(roi_left, size_, "flow_stereo: left ROI mask", true);
  check_image(roi_right, size_, "flow_stereo: right ROI mask", true);
  const Params& p = params_;
  const int H = size_.height, W = size_.width;
  const int blocks = static_cast<int>(block_disparity_.size());
  const size_t max_points =
      static_cast<size_t>(p.points_all_block_rows ? H : blocks) * static_cast<size_t>(W);
  out.clear();
  if (out.capacity() < max_points) out.reserve(max_points);

  const bool recent_l =
      p.positions_from_recent && !left.recent.empty() && (!p.recent_both || !right.recent.empty());
  const bool recent_r = recent_l && p.recent_both;
  if (recent_l) check_image(left.recent, size_, "flow_stereo: left recent mask", false);
  if (recent_r) check_image(right.recent, size_, "flow_stereo: right recent mask", false);
  const cv::Mat& PL = recent_l ? left.recent : left.flow;
  const cv::Mat& PR = recent_r ? right.recent : right.flow;
  // Positions from `recent` count its motion pixels (255), not the vacated ones.
  const int tl = recent_l ? kVacatedMotion : exist_u8_;
  const int tr = recent_r ? kVacatedMotion : exist_u8_;
  gray_a_ = gray_b_ = nullptr;
  if (p.edge_refine && p.points_at_run_centres && !left.gray.empty() && !right.gray.empty()) {
    check_image(left.gray, size_, "flow_stereo: left gray image", false);
    check_image(right.gray, size_, "flow_stereo: right gray image", false);
    gray_a_ = sign_ > 0 ? &left.gray : &right.gray;
    gray_b_ = sign_ > 0 ? &right.gray : &left.gray;
  }
  prev_right_ = nullptr;
  const int64_t prev_age = right.t_ns - right.prev_t_ns;
  if (gray_a_ != nullptr && p.skew_compensation && !right.prev_gray.empty() &&
      right.prev_t_ns > 0 && prev_age > 0 && prev_age <= kSkewMaxIntervalNs &&
      right.t_ns != left.t_ns) {
    check_image(right.prev_gray, size_, "flow_stereo: right previous gray image", false);
    prev_right_ = &right.prev_gray;
    prev_dt_s_ = static_cast<double>(prev_age) * 1e-9;
    to_left_s_ = static_cast<double>(left.t_ns - right.t_ns) * 1e-9;
  }
  support_.clear();

  matched_blocks_ = 0;
  for (int b = 0; b < blocks; ++b) {
    const int v0 = b * p.row_step;
    const int v1 = std::min(v0 + p.row_step, H);
    const int vs = v0 + (v1 - v0 - 1) / 2;  // sample row: the block's middle row
    std::fill(score_.begin(), score_.end(), 0);
    std::fill(count_.begin(), count_.end(), 0);
    const int r0 = p.sum_block_rows ? v0 : vs;
    const int r1 = p.sum_block_rows ? v1 : vs + 1;
    for (int v = r0; v < r1; ++v) {
      if (p.correlation == Correlation::kBinary)
        correlate_binary_row(v, left.flow, right.flow, roi_left, roi_right);
      else
        correlate_weighted_row(v, left.flow, right.flow, roi_left, roi_right);
    }
    float d_star = 0.f;
    if (!pick_disparity(d_star)) {
      block_disparity_[b] = std::numeric_limits<float>::quiet_NaN();
      continue;
    }
    block_disparity_[b] = d_star;
    ++matched_blocks_;
    const int e0 = p.points_all_block_rows ? v0 : vs;
    const int e1 = p.points_all_block_rows ? v1 : vs + 1;
    const size_t before = out.size();
    for (int v = e0; v < e1; ++v) emit_matches(v, d_star, PL, tl, PR, tr, roi_left, roi_right, out);
    // The fallback is for sparse single-frame masks; a block whose recent motion there is only
    // vacated pixels has seen the stream leave (a falling blob's trail): it gets no point.
    if (recent_l && p.recent_fallback && out.size() == before && !has_vacated_motion(PL, e0, e1)) {
      for (int v = e0; v < e1; ++v)
        emit_matches(v, d_star, left.flow, exist_u8_, right.flow, exist_u8_, roi_left, roi_right,
                     out);
    }
    if (gray_a_ != nullptr && p.edge_unmatched == EdgeUnmatched::kBlockMedian)
      fill_unmatched(out, before, d_star);
  }
  if (gray_a_ != nullptr && p.edge_unmatched == EdgeUnmatched::kDropIsolated) drop_isolated(out);
  gray_a_ = gray_b_ = nullptr;
  prev_right_ = nullptr;
}

}  // namespace stereoflow
