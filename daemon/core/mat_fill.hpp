// Allocation-free fill of a whole image.
#pragma once

#include <cstdint>
#include <cstring>

#include <opencv2/core.hpp>

namespace stereoflow {

/// Sets every byte of `m` to `value` (0 also zeroes float images), row by row. cv::Mat::setTo
/// wraps the scalar in a heap-allocated buffer on every call, which a per-frame path must not.
inline void fill_bytes(cv::Mat& m, uint8_t value) {
  const size_t row_bytes = static_cast<size_t>(m.cols) * m.elemSize();
  for (int r = 0; r < m.rows; ++r) std::memset(m.ptr(r), value, row_bytes);
}

}  // namespace stereoflow
