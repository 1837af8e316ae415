// Decoding of camera frames to 8-bit gray: MJPEG through libjpeg(-turbo) (luma only, no color
// conversion), YUYV (the Y samples) and GREY (a copy honouring the driver's line stride).
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// Decodes MJPEG frames straight to grayscale into a caller-owned, reused cv::Mat. Holds one
/// libjpeg decompressor and a scratch buffer, so one instance per camera thread.
class MjpegDecoder {
 public:
  MjpegDecoder();
  ~MjpegDecoder();
  MjpegDecoder(const MjpegDecoder&) = delete;
  MjpegDecoder& operator=(const MjpegDecoder&) = delete;

  /// Decodes `jpeg` into `gray` (CV_8UC1, reallocated only when the size changes). Many UVC
  /// cameras send JPEGs without a DHT segment (Motion-JPEG relies on the standard tables of
  /// JPEG Annex K.3); those tables are inserted first. Returns false (and leaves a reason in
  /// last_error()) for a corrupt or truncated frame, which cameras do send occasionally: any
  /// decoder error, and any warning that means image data is missing or damaged (a scan cut
  /// short, a bad Huffman code). Junk bytes before a marker and a missing EOI leave the image
  /// whole and are accepted.
  bool decode(std::span<const uint8_t> jpeg, cv::Mat& gray);

  /// Decode speed over accuracy (libjpeg's fast integer DCT). Off by default.
  void set_fast(bool fast) { fast_ = fast; }
  const char* last_error() const { return error_; }

 private:
  struct Jpeg;  // libjpeg's decompressor and error manager (jpeglib.h stays out of this header)
  std::unique_ptr<Jpeg> jpeg_;
  std::vector<uint8_t> patched_;  // scratch for frames lacking Huffman tables
  bool fast_ = false;
  const char* error_ = "";
};

/// True when the JPEG stream has a DHT segment before its first SOS (scan start).
bool jpeg_has_huffman_tables(std::span<const uint8_t> jpeg);

/// Copies `jpeg` into `out` with the standard Huffman tables (JPEG Annex K.3) inserted right
/// after SOI when it has none; otherwise copies it unchanged. Returns false when the stream
/// does not start with SOI. `out` keeps its capacity from call to call.
bool insert_default_huffman_tables(std::span<const uint8_t> jpeg, std::vector<uint8_t>& out);

/// Takes the Y samples of a packed YUYV (YUY2) image with `bytes_per_line` stride.
void yuyv_to_gray(const uint8_t* data, int width, int height, size_t bytes_per_line, cv::Mat& gray);

/// Copies an 8-bit GREY image with `bytes_per_line` stride.
void grey_to_gray(const uint8_t* data, int width, int height, size_t bytes_per_line, cv::Mat& gray);

}  // namespace stereoflow
