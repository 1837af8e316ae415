// A USB (UVC) camera through Video4Linux2 with direct ioctls: format/size/rate negotiation,
// controls read back after setting, mmap streaming with a few buffers, decoding to gray,
// kernel timestamps and sequence numbers, and reopening with backoff after unplug or stall.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "daemon/capture/capture_log.hpp"
#include "daemon/capture/frame_source.hpp"
#include "daemon/capture/mjpeg_decoder.hpp"
#include "daemon/capture/source_config.hpp"
#include "daemon/capture/v4l2_device.hpp"

struct v4l2_buffer;  // linux/videodev2.h, kept out of this header

namespace stereoflow {

/// FourCC code as V4L2 packs it ('M','J','P','G' -> V4L2_PIX_FMT_MJPEG).
constexpr uint32_t fourcc(char a, char b, char c, char d) {
  return uint32_t(uint8_t(a)) | uint32_t(uint8_t(b)) << 8 | uint32_t(uint8_t(c)) << 16 |
         uint32_t(uint8_t(d)) << 24;
}
/// "MJPG" for V4L2_PIX_FMT_MJPEG.
std::string fourcc_to_string(uint32_t code);

/// What the driver actually gave, read back after VIDIOC_S_FMT / VIDIOC_S_PARM.
struct V4l2Format {
  uint32_t pixel_format = 0;
  int width = 0, height = 0;
  uint32_t bytes_per_line = 0;
  uint32_t size_image = 0;
  double fps = 0;  ///< from the frame interval read back (0 when the driver has none)
};

/// A control as set from the configuration and read back from the driver.
struct AppliedControl {
  std::string name;       ///< the configured name
  uint32_t id = 0;        ///< V4L2 control id
  int64_t requested = 0;  ///< after unit conversion and clamping to the driver's range
  int64_t applied = 0;    ///< VIDIOC_G_CTRL after setting
};

/// One camera. Not thread-safe except state(), dropped(), name() and the counters, which the
/// daemon's status thread may read while the camera thread calls next().
class V4l2Camera final : public FrameSource {
 public:
  /// Does not block: the device is opened on the first next() call, so a missing camera
  /// is reported as down (and retried) rather than failing construction. `config.kind` is
  /// ignored; the V4L2 fields are used.
  V4l2Camera(const SourceConfig& config, std::unique_ptr<V4l2Device> device,
             CaptureLog log = stderr_capture_log());
  ~V4l2Camera() override;

  bool next(CapturedFrame& out, std::chrono::milliseconds timeout) override;
  SourceState state() const override { return state_.load(); }
  std::string name() const override;
  uint64_t dropped() const override { return dropped_.load(); }

  /// Times the device was (re)opened and streamed successfully.
  uint64_t stream_starts() const { return stream_starts_.load(); }
  /// Frames the driver flagged as erroneous or that failed to decode (also in dropped()).
  uint64_t corrupt_frames() const override { return corrupt_.load(); }
  /// False from a reopen that found no device node until one that opens it.
  bool present() const override { return !absent_.load(); }
  /// The format of the current (or last) stream.
  V4l2Format format() const;
  /// Controls applied when the stream was last opened.
  std::vector<AppliedControl> applied_controls() const;

 private:
  struct Buffer {
    void* data = nullptr;
    size_t length = 0;
  };

  bool open_and_start();
  bool negotiate_format();
  void negotiate_frame_rate();
  void apply_controls();
  bool start_streaming();
  void stop(const std::string& reason, bool failure);
  void mark_down();  // schedules the next reopen with exponential backoff
  bool convert(const ::v4l2_buffer& buf, CapturedFrame& out);
  void log(LogLevel level, const std::string& message) const;

  SourceConfig config_;
  std::unique_ptr<V4l2Device> dev_;
  CaptureLog log_;
  MjpegDecoder mjpeg_;

  bool open_ = false;
  std::vector<Buffer> buffers_;
  V4l2Format format_;
  std::vector<AppliedControl> controls_;
  std::string node_;

  int64_t retry_at_ns_ = 0;
  int64_t backoff_ns_ = 0;
  int64_t stream_start_ns_ = 0;
  int64_t last_frame_ns_ = 0;
  bool have_frame_in_stream_ = false;
  uint32_t last_driver_seq_ = 0;
  int64_t sequence_base_ = 0;
  uint64_t next_sequence_ = 0;
  bool warned_timestamp_ = false;
  bool warned_size_ = false;
  bool reported_missing_ = false;

  mutable std::mutex info_mutex_;  // guards node_, format_, controls_ for the status thread
  std::atomic<SourceState> state_{SourceState::kStarting};
  std::atomic<uint64_t> dropped_{0};
  std::atomic<uint64_t> corrupt_{0};
  std::atomic<uint64_t> stream_starts_{0};
  std::atomic<bool> absent_{false};
};

}  // namespace stereoflow
