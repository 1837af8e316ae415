// Dense single-level Lucas–Kanade optical flow with the semantics of OpenCV's removed legacy
// cvCalcOpticalFlowLK (semantics in docs/algorithms/flow_detection.md §1), which the pouring
// paper's flow detector uses.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// Dense Lucas–Kanade flow, one vector per pixel, no pyramid, no iterations.
///
/// Ix, Iy: unnormalised 3x3 Sobel of the previous frame A (replicated border, gain 8);
/// It = B - A. The products Ix², IxIy, Iy², IxIt, IyIt are summed over a separable binomial
/// window ([1 2 1] or [1 4 6 4 1], unnormalised, truncated at the image border) and solved by
/// Cramer's rule, u = 8(Sxy·Syt − Syy·Sxt)/det, v = 8(Sxy·Sxt − Sxx·Syt)/det. When det is exactly
/// zero the normal flow along n = (Sxx+Sxy, Syy+Sxy) is used: (u, v) = −8(Sxt+Syt)·n/|n|², or 0
/// when n = 0. The sums are exact integers held in float (window 3) and det and the numerators are
/// formed in double, so "det == 0" is the exact integer test.
///
/// One fused row sweep with rolling row buffers; nothing is allocated after the first call for a
/// given width. Not thread-safe: use one instance per thread (per camera).
class DenseLucasKanade {
 public:
  struct Params {
    /// Window side in pixels: 3 (paper, weights [1 2 1]) or 5 (weights [1 4 6 4 1]).
    int window = 3;
  };

  DenseLucasKanade();
  explicit DenseLucasKanade(const Params& p);

  /// prev A, curr B: CV_8UC1 of the same size. vx, vy: CV_32FC1 flow A->B in px/frame,
  /// +x right, +y down; (re)allocated only when their size or type differ.
  /// Throws InputError on empty, mistyped or mismatched inputs.
  void compute(const cv::Mat& prev, const cv::Mat& curr, cv::Mat& vx, cv::Mat& vy);

  /// Fused fast path: the squared speed vx² + vy² only (CV_32FC1, px²/frame²).
  void speed_squared(const cv::Mat& prev, const cv::Mat& curr, cv::Mat& speed_sq);

  /// Fused threshold (the paper's I_flw1): mask = 255 where the float squared speed that
  /// speed_squared() returns is > threshold_px², else 0 (CV_8UC1). Same values, less memory
  /// traffic, since the speed image is never stored.
  void speed_mask(const cv::Mat& prev, const cv::Mat& curr, float threshold_px, cv::Mat& mask);

  const Params& params() const { return params_; }

 private:
  enum class Output { kFlow, kSpeedSquared, kMask };
  void sweep(const cv::Mat& prev, const cv::Mat& curr, Output what, cv::Mat& out0, cv::Mat* out1,
             float threshold_sq);
  void check(const cv::Mat& prev, const cv::Mat& curr) const;
  void ensure_buffers(int width);

  Params params_;
  int width_ = 0;
  // Row buffers (floats): vertical Sobel parts, the five products, a ring of horizontally
  // windowed product rows (window rows x 5 channels), the five window sums of one output row.
  std::vector<float> buf_;
  float* sv_ = nullptr;
  float* dv_ = nullptr;
  float* prod_[5] = {};
  float* ring_ = nullptr;
  float* sums_[5] = {};
  float* zero_row_ = nullptr;
  size_t row_stride_ = 0;  // floats per ring row (one channel)
};

}  // namespace stereoflow
