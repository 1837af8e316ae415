// The boundary between frame producers (V4L2 camera, sequence replay, synthetic scene) and the
// processing loop. One source per camera: the two cameras are not synchronized and each has
// its own thread.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

namespace stereoflow {

/// One captured frame of one camera, already decoded to 8-bit gray (not rectified).
struct CapturedFrame {
  cv::Mat gray;           ///< CV_8UC1; the source may reuse the buffer on the next call
  int64_t t_ns = 0;       ///< capture time, CLOCK_MONOTONIC ns (kernel buffer timestamp)
  uint64_t sequence = 0;  ///< driver/source sequence number; gaps are dropped frames
};

/// Health of a source as the daemon reports it.
enum class SourceState { kStarting, kStreaming, kDown, kEnded };

/// A producer of frames for one camera.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  /// Blocks up to `timeout` for the next frame. Returns false on timeout, when the source is
  /// down (it recovers on its own, e.g. a camera reopening) or when it has ended; `state()`
  /// says which.
  virtual bool next(CapturedFrame& out, std::chrono::milliseconds timeout) = 0;
  virtual SourceState state() const = 0;
  /// A human-readable name (device path, sequence dir, "synthetic:left").
  virtual std::string name() const = 0;
  /// Frames the source knows it lost (sequence gaps, queue overflow).
  virtual uint64_t dropped() const = 0;
  /// Of those, frames that arrived damaged (failed to decode, flagged by the driver).
  virtual uint64_t corrupt_frames() const { return 0; }
  /// False while the device is known to be absent (a camera unplugged); sources without a
  /// device are always present.
  virtual bool present() const { return true; }
};

}  // namespace stereoflow
