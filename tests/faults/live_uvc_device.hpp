// A fake UVC camera on the real clock, for running the real daemon (Service, with its V4l2Camera
// sources) without hardware and injecting camera faults while it runs. It answers the ioctls
// V4l2Camera uses the way uvcvideo does (MJPEG at the requested size and rate, mmap buffers,
// ENODEV once unplugged), produces a frame every frame period on CLOCK_MONOTONIC with kernel
// timestamps, and takes faults from the test thread: unplug/replug, stall/resume (frames stop
// without an error), the next frames corrupt or truncated, and frames of another size than the
// negotiated one. tests/capture/v4l2_camera_test.cpp's FakeUvcDevice covers the negotiation
// details on fake time; this one is about a running daemon.
#pragma once

#include <linux/videodev2.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/capture/start_clock.hpp"
#include "daemon/capture/v4l2_device.hpp"

namespace stereoflow::testing {

/// What the test does to the camera; shared with the LiveUvcDevice the camera owns.
class LiveUvcCamera {
 public:
  enum class Damage { kCorrupt, kTruncated };

  /// `node` is what the configured device path resolves to; `phase_ns` offsets its frame times.
  LiveUvcCamera(std::string node, int64_t phase_ns, uint64_t seed)
      : node_(std::move(node)), phase_ns_(phase_ns), seed_(seed) {}

  void unplug() {
    std::lock_guard lock(mu_);
    present_ = false;
    cv_.notify_all();
  }
  void replug() {
    std::lock_guard lock(mu_);
    present_ = true;
    cv_.notify_all();
  }
  /// Frames stop coming; the device stays present and answers every ioctl.
  void stall() {
    std::lock_guard lock(mu_);
    stalled_ = true;
  }
  void resume() {
    std::lock_guard lock(mu_);
    stalled_ = false;
    ++resumed_;  // frames restart on the grid from now: the stall produced no frames to count
    cv_.notify_all();
  }
  /// The next `n` frames delivered are damaged that way.
  void damage_next(Damage d, int n) {
    std::lock_guard lock(mu_);
    for (int i = 0; i < n; ++i) damage_.push_back(d);
  }
  /// From now on frames are JPEGs of `size` (the driver still reports the negotiated size);
  /// an empty size goes back to the negotiated one.
  void send_size(cv::Size size) {
    std::lock_guard lock(mu_);
    forced_size_ = size;
  }
  /// Frames delivered so far, and of those damaged / of a forced size.
  uint64_t delivered() const { return delivered_.load(); }
  uint64_t damaged() const { return damaged_.load(); }
  uint64_t resized() const { return resized_.load(); }
  int opens() const { return opens_.load(); }

 private:
  friend class LiveUvcDevice;

  /// The JPEG of this camera's picture at `size` (made once per size).
  const std::vector<uint8_t>& jpeg(cv::Size size) {
    auto it = jpegs_.find({size.width, size.height});
    if (it != jpegs_.end()) return it->second;
    cv::Mat img(size, CV_8UC1);
    cv::RNG rng(seed_);
    rng.fill(img, cv::RNG::UNIFORM, 0, 256);
    cv::GaussianBlur(img, img, cv::Size(7, 7), 2.0);
    std::vector<uint8_t> bytes;
    cv::imencode(".jpg", img, bytes, {cv::IMWRITE_JPEG_QUALITY, 90});
    return jpegs_[{size.width, size.height}] = std::move(bytes);
  }

  std::mutex mu_;
  std::condition_variable cv_;
  const std::string node_;
  const int64_t phase_ns_;
  const uint64_t seed_;
  bool present_ = true;
  bool stalled_ = false;
  uint64_t resumed_ = 0;
  std::deque<Damage> damage_;
  cv::Size forced_size_;
  std::map<std::pair<int, int>, std::vector<uint8_t>> jpegs_;
  std::atomic<uint64_t> delivered_{0}, damaged_{0}, resized_{0};
  std::atomic<int> opens_{0};
};

/// The V4l2Device a V4l2Camera owns; all state lives in the shared LiveUvcCamera.
class LiveUvcDevice final : public V4l2Device {
 public:
  explicit LiveUvcDevice(std::shared_ptr<LiveUvcCamera> cam) : cam_(std::move(cam)) {}

  std::string resolve(const std::string&) override {
    std::lock_guard lock(cam_->mu_);
    return cam_->present_ ? cam_->node_ : std::string();
  }
  int open(const std::string&) override {
    std::lock_guard lock(cam_->mu_);
    if (!cam_->present_) return -ENOENT;
    open_ = true;
    ++cam_->opens_;
    return 0;
  }
  void close() override {
    std::lock_guard lock(cam_->mu_);
    open_ = streaming_ = false;
    queued_.clear();
  }
  int wait_readable(std::chrono::milliseconds timeout) override {
    std::unique_lock lock(cam_->mu_);
    const auto ready = [&] {
      catch_up();
      return !cam_->present_ || frame_due(monotonic_now_ns());
    };
    const int64_t deadline = monotonic_now_ns() + timeout.count() * 1'000'000;
    while (!ready()) {
      const int64_t now = monotonic_now_ns();
      if (now >= deadline) return 0;
      // The next frame time, or the deadline: the condition variable also wakes on faults.
      int64_t until = deadline;
      if (streaming_ && !cam_->stalled_) until = std::min(until, next_due_ns_);
      cam_->cv_.wait_for(lock, std::chrono::nanoseconds(std::max<int64_t>(until - now, 100'000)));
    }
    return 1;  // uvcvideo wakes pollers on disconnect; DQBUF then says ENODEV
  }
  void* mmap(size_t length, int64_t offset) override {
    const size_t i = static_cast<size_t>(offset / kBufferStride);
    if (i >= buffers_.size() || length != buffers_[i].size()) return nullptr;
    return buffers_[i].data();
  }
  void munmap(void*, size_t) override {}
  int64_t now_ns() override { return monotonic_now_ns(); }
  void sleep_until(int64_t t_ns) override { sleep_until_monotonic_ns(t_ns); }

  int ioctl(unsigned long request, void* arg) override {
    std::lock_guard lock(cam_->mu_);
    if (!cam_->present_ || !open_) return -ENODEV;
    switch (request) {
      case VIDIOC_QUERYCAP: {
        auto* cap = static_cast<v4l2_capability*>(arg);
        std::strcpy(reinterpret_cast<char*>(cap->driver), "uvcvideo");
        std::strcpy(reinterpret_cast<char*>(cap->card), "Live Fake UVC Camera");
        std::strcpy(reinterpret_cast<char*>(cap->bus_info), "usb-fake");
        cap->device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
        cap->capabilities = cap->device_caps | V4L2_CAP_DEVICE_CAPS;
        return 0;
      }
      case VIDIOC_ENUM_FMT: {
        auto* d = static_cast<v4l2_fmtdesc*>(arg);
        if (d->index >= 1) return -EINVAL;
        d->pixelformat = V4L2_PIX_FMT_MJPEG;
        return 0;
      }
      case VIDIOC_S_FMT: {
        if (streaming_) return -EBUSY;
        auto* f = static_cast<v4l2_format*>(arg);
        fmt_.pixelformat = V4L2_PIX_FMT_MJPEG;
        fmt_.width = f->fmt.pix.width;  // any size is offered
        fmt_.height = f->fmt.pix.height;
        fmt_.field = V4L2_FIELD_NONE;
        fmt_.bytesperline = 0;
        fmt_.sizeimage = fmt_.width * fmt_.height;  // uvcvideo's MJPEG buffer bound
        f->fmt.pix = fmt_;
        return 0;
      }
      case VIDIOC_G_FMT:
        static_cast<v4l2_format*>(arg)->fmt.pix = fmt_;
        return 0;
      case VIDIOC_S_PARM: {
        auto* p = static_cast<v4l2_streamparm*>(arg);
        if (p->parm.capture.timeperframe.denominator > 0) interval_ = p->parm.capture.timeperframe;
        p->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
        p->parm.capture.timeperframe = interval_;
        return 0;
      }
      case VIDIOC_G_PARM: {
        auto* p = static_cast<v4l2_streamparm*>(arg);
        p->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
        p->parm.capture.timeperframe = interval_;
        return 0;
      }
      case VIDIOC_REQBUFS: {
        auto* r = static_cast<v4l2_requestbuffers*>(arg);
        if (r->memory != V4L2_MEMORY_MMAP) return -EINVAL;
        queued_.clear();
        // Room for the largest frame a test sends (a camera that switched to a bigger mode).
        buffers_.assign(std::min<uint32_t>(r->count, 8),
                        std::vector<uint8_t>(std::max<size_t>(fmt_.sizeimage, kMinBuffer)));
        r->count = static_cast<uint32_t>(buffers_.size());
        return 0;
      }
      case VIDIOC_QUERYBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        if (b->index >= buffers_.size()) return -EINVAL;
        b->length = static_cast<uint32_t>(buffers_[b->index].size());
        b->m.offset = static_cast<uint32_t>(b->index * kBufferStride);
        return 0;
      }
      case VIDIOC_QBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        if (b->index >= buffers_.size() || std::count(queued_.begin(), queued_.end(), b->index))
          return -EINVAL;
        queued_.push_back(b->index);
        return 0;
      }
      case VIDIOC_STREAMON:
        if (buffers_.empty()) return -EINVAL;
        streaming_ = true;
        sequence_ = 0;
        next_due_ns_ = aligned_due(monotonic_now_ns());
        return 0;
      case VIDIOC_STREAMOFF:
        streaming_ = false;
        queued_.clear();
        return 0;
      case VIDIOC_DQBUF:
        return dequeue(*static_cast<v4l2_buffer*>(arg));
      default:
        return -ENOTTY;  // no controls: the tests configure none
    }
  }

 private:
  static constexpr int64_t kBufferStride = 0x1000000;
  static constexpr size_t kMinBuffer = 1280 * 720;

  int64_t period_ns() const {
    return interval_.denominator
               ? int64_t{1'000'000'000} * interval_.numerator / interval_.denominator
               : 16'666'667;
  }
  // The first frame time at or after `t` on this camera's grid (phase_ns + k * period).
  int64_t aligned_due(int64_t t) const {
    const int64_t p = period_ns();
    const int64_t k = (t - cam_->phase_ns_ + p - 1) / p;
    return cam_->phase_ns_ + k * p;
  }
  void catch_up() {
    if (resumed_seen_ == cam_->resumed_) return;
    resumed_seen_ = cam_->resumed_;
    next_due_ns_ = aligned_due(monotonic_now_ns());
  }
  bool frame_due(int64_t now) const {
    return streaming_ && !cam_->stalled_ && !queued_.empty() && now >= next_due_ns_;
  }

  // The newest frame that is due; frames the consumer was too late for are the driver's drops
  // (a gap in the sequence numbers), as with a real camera whose buffers were all in use.
  int dequeue(v4l2_buffer& b) {
    if (!streaming_) return -EINVAL;
    catch_up();
    const int64_t now = monotonic_now_ns();
    if (!frame_due(now)) return -EAGAIN;
    const int64_t p = period_ns();
    const int64_t late = (now - next_due_ns_) / p;
    const int64_t t = next_due_ns_ + late * p;
    sequence_ += static_cast<uint32_t>(late);
    next_due_ns_ = t + p;
    const uint32_t i = queued_.front();
    queued_.pop_front();
    const bool resized = cam_->forced_size_.area() > 0;
    std::vector<uint8_t> bytes =
        cam_->jpeg(resized ? cam_->forced_size_ : cv::Size(int(fmt_.width), int(fmt_.height)));
    bool damaged = false;
    if (!cam_->damage_.empty()) {
      damaged = true;
      if (cam_->damage_.front() == LiveUvcCamera::Damage::kTruncated) {
        bytes.resize(bytes.size() / 2);  // the transfer ended half-way through the scan
      } else {
        // A run of bytes in the scan turned into marker bytes (bit errors on the wire).
        std::fill(bytes.begin() + static_cast<long>(bytes.size() / 3),
                  bytes.begin() + static_cast<long>(bytes.size() / 3) + 8, uint8_t{0xFF});
      }
      cam_->damage_.pop_front();
    }
    const size_t n = std::min(bytes.size(), buffers_[i].size());
    std::memcpy(buffers_[i].data(), bytes.data(), n);
    b.index = i;
    b.bytesused = static_cast<uint32_t>(n);
    b.sequence = sequence_++;
    b.timestamp.tv_sec = t / 1'000'000'000;
    b.timestamp.tv_usec = (t % 1'000'000'000) / 1000;
    b.flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | V4L2_BUF_FLAG_TSTAMP_SRC_SOE;
    ++cam_->delivered_;
    if (damaged) ++cam_->damaged_;
    if (resized) ++cam_->resized_;
    return 0;
  }

  std::shared_ptr<LiveUvcCamera> cam_;
  bool open_ = false, streaming_ = false;
  v4l2_pix_format fmt_{};
  v4l2_fract interval_{1, 30};
  std::vector<std::vector<uint8_t>> buffers_;
  std::deque<uint32_t> queued_;
  uint32_t sequence_ = 0;
  int64_t next_due_ns_ = 0;
  uint64_t resumed_seen_ = 0;
};

}  // namespace stereoflow::testing
