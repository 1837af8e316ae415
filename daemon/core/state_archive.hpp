// A byte image of a stage's temporal state (every buffer that carries history), so that a
// recording can start the replay's flow stages where the live ones were (docs/formats.md,
// SEQ/state/). One list of members per class serves both directions (state_io below), so the
// saving and the loading side cannot disagree.
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <type_traits>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/input_error.hpp"

namespace stereoflow {

/// Counts the bytes a StateWriter will write (to reserve them at once).
class StateSizer {
 public:
  template <typename T>
  void io(const T&) {
    static_assert(std::is_trivially_copyable_v<T>);
    n_ += sizeof(T);
  }
  template <typename T>
  void io(const std::vector<T>& v) {
    n_ += sizeof(uint64_t) + v.size() * sizeof(T);
  }
  void io(const cv::Mat& m) { n_ += 3 * sizeof(int32_t) + m.total() * m.elemSize(); }
  size_t bytes() const { return n_; }

 private:
  size_t n_ = 0;
};

/// Appends values to a byte buffer. Mats are written as type, rows, cols and their pixels;
/// vectors as their size and elements; trivially copyable values as their bytes.
class StateWriter {
 public:
  explicit StateWriter(std::vector<uint8_t>& out) : out_(out) {}
  template <typename T>
  void io(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    put(&v, sizeof(T));
  }
  template <typename T>
  void io(const std::vector<T>& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    io(static_cast<uint64_t>(v.size()));
    put(v.data(), v.size() * sizeof(T));
  }
  void io(const cv::Mat& m) {
    io(static_cast<int32_t>(m.type()));
    io(static_cast<int32_t>(m.rows));
    io(static_cast<int32_t>(m.cols));
    const size_t row = m.cols * m.elemSize();
    for (int y = 0; y < m.rows; ++y) put(m.ptr(y), row);
  }

 private:
  void put(const void* p, size_t n) {
    const size_t at = out_.size();
    out_.resize(at + n);
    if (n) std::memcpy(out_.data() + at, p, n);
  }
  std::vector<uint8_t>& out_;
};

/// Reads what a StateWriter wrote, in the same order; throws InputError (naming `what`) when
/// the bytes run out or a value does not fit.
class StateReader {
 public:
  StateReader(const uint8_t* data, size_t size, std::string what)
      : p_(data), end_(data + size), what_(std::move(what)) {}
  template <typename T>
  void io(T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    get(&v, sizeof(T));
  }
  template <typename T>
  void io(std::vector<T>& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    uint64_t n = 0;
    io(n);
    if (n > static_cast<uint64_t>(end_ - p_) / sizeof(T)) fail("vector longer than the file");
    v.resize(static_cast<size_t>(n));
    get(v.data(), v.size() * sizeof(T));
  }
  void io(cv::Mat& m) {
    int32_t type = 0, rows = 0, cols = 0;
    io(type);
    io(rows);
    io(cols);
    if (rows < 0 || cols < 0 || type < 0 || type >= CV_DEPTH_MAX * CV_CN_MAX)
      fail("bad image header");
    if (rows == 0 || cols == 0) {
      m.release();
      return;
    }
    m.create(rows, cols, type);
    const size_t row = m.cols * m.elemSize();
    for (int y = 0; y < m.rows; ++y) get(m.ptr(y), row);
  }
  /// Everything read: the file must end here.
  void finish() const {
    if (p_ != end_) fail("trailing bytes");
  }

 private:
  void get(void* p, size_t n) {
    if (n > static_cast<size_t>(end_ - p_)) fail("truncated");
    if (n) std::memcpy(p, p_, n);
    p_ += n;
  }
  [[noreturn]] void fail(const char* why) const {
    throw InputError(what_, std::string("flow state: ") + why);
  }
  const uint8_t* p_;
  const uint8_t* end_;
  std::string what_;
};

}  // namespace stereoflow
