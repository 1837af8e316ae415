// Allocation-free filters on binary 8-bit masks (0 / non-zero), with the results of OpenCV's
// cv::dilate / cv::erode (rectangular element, default border) and cv::blur (1 x k, default
// REFLECT_101 border), which the flow detector's chain is defined by. OpenCV's versions build a
// filter engine (heap allocations) on every call; these reuse one workspace.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// Workspace for binary mask filters. Input masks are CV_8UC1 where any non-zero pixel is set;
/// outputs are 0/255. Buffers grow on the first call for a size and are reused after that.
/// dilate/erode may run in place (`dst` = `src`); vertical_mean may not. Not thread-safe: one
/// instance per thread.
class BinaryMorphology {
 public:
  BinaryMorphology();

  /// Max over a (2 rx + 1) x (2 ry + 1) rectangle; outside the image counts as unset
  /// (cv::dilate with that rectangle, or with a 3x3 element and rx = ry = iterations).
  void dilate(const cv::Mat& src, cv::Mat& dst, int rx, int ry);
  /// Min over the rectangle; outside the image counts as set (cv::erode's default border).
  void erode(const cv::Mat& src, cv::Mat& dst, int rx, int ry);
  /// cv::blur(src, dst, Size(1, k)) of a 0/255 mask: the mean of the k pixels in rows
  /// y - k/2 .. y - k/2 + k - 1 (REFLECT_101 border), rounded exactly as OpenCV rounds.
  void vertical_mean(const cv::Mat& src, cv::Mat& dst, int k);
  /// dst = mask where vertical_mean(src, k) would be non-zero, 0 elsewhere, without forming the
  /// mean (the flow chain's I_flw4 = I_flw3 where I_fmask > 0). dst may be mask, not src.
  void mask_where_vertical_mean(const cv::Mat& src, int k, const cv::Mat& mask, cv::Mat& dst);

 private:
  void horizontal(const cv::Mat& src, int rx, bool max_filter);
  void vertical(cv::Mat& dst, int ry, bool max_filter, int rows);
  const std::vector<uint8_t>& mean_lut(int k);
  void start_window_counts(const cv::Mat& src, int k);
  void slide_window_counts(const cv::Mat& src, int k, int y);

  cv::Mat tmp_;  // horizontal pass result, 0/1
  std::vector<uint8_t> row_a_, row_b_;
  std::vector<uint16_t> count_;
  std::vector<std::vector<uint8_t>> luts_;  // luts_[k][count] = OpenCV's rounded 255*count/k
};

}  // namespace stereoflow
