// V4l2Camera tested WITHOUT hardware, up to the device boundary: everything the camera does
// (format/size/rate negotiation, controls with read-back, mmap buffer handling, decoding,
// timestamps, sequence-gap counting, the unplug/stall/reconnect state machine) runs for real
// against FakeUvcDevice below, which answers the ioctls the way the uvcvideo driver does
// (lists YUYV then MJPG, snaps sizes and frame intervals to the ones it supports, clamps and
// rounds controls, refuses a manual exposure time while auto exposure is on, fails with
// ENODEV once unplugged). What is NOT covered here: the real kernel driver and USB, i.e.
// LinuxV4l2Device's few lines of open/ioctl/poll/mmap; time is fake and steps only when the
// camera waits, so no test depends on the wall clock.
#include "daemon/capture/v4l2_camera.hpp"

#include <linux/videodev2.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <deque>
#include <filesystem>
#include <map>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace stereoflow {
namespace {

constexpr int64_t kMs = 1'000'000;

struct FakeFrame {
  std::vector<uint8_t> bytes;
  uint32_t sequence = 0;
  int64_t t_ns = 0;
  bool error_flag = false;
};

struct FakeControl {
  v4l2_queryctrl q{};
  int32_t value = 0;
};

class FakeUvcDevice final : public V4l2Device {
 public:
  // --- what the test controls ---------------------------------------------------------
  std::map<std::string, std::string> nodes = {
      {"/dev/v4l/by-path/pci-0000:00:14.0-usb-0:1:1.0-video-index0", "/dev/video2"},
      {"/dev/video2", "/dev/video2"}};
  bool present = true;
  bool metadata_only = false;
  bool monotonic_timestamps = true;
  std::deque<FakeFrame> pending;  // frames the "sensor" will produce
  int64_t now = 1'000 * kMs;
  int yuyv_padding = 0;
  int open_error = 0;  // -errno open() fails with while the node is present (e.g. -EBUSY)

  // --- what the test observes ---------------------------------------------------------
  std::vector<int64_t> open_attempt_ns;
  int opens = 0;
  int streamons = 0;
  bool is_open = false;
  bool streaming = false;
  int mapped = 0;
  std::map<uint32_t, FakeControl> controls;
  v4l2_pix_format fmt{};
  v4l2_fract interval{1, 30};

  FakeUvcDevice() {
    add_control(V4L2_CID_BRIGHTNESS, "Brightness", V4L2_CTRL_TYPE_INTEGER, -64, 64, 2, 0);
    add_control(V4L2_CID_GAIN, "Gain", V4L2_CTRL_TYPE_INTEGER, 0, 100, 1, 0);
    add_control(V4L2_CID_EXPOSURE_AUTO, "Auto Exposure", V4L2_CTRL_TYPE_MENU, 0, 3, 1, 3);
    add_control(V4L2_CID_EXPOSURE_ABSOLUTE, "Exposure Time, Absolute", V4L2_CTRL_TYPE_INTEGER, 3,
                2047, 1, 250);
    add_control(V4L2_CID_CAMERA_CLASS_BASE + 0x100, "LED1 Mode", V4L2_CTRL_TYPE_MENU, 0, 3, 1, 3);
    fmt.pixelformat = V4L2_PIX_FMT_YUYV;
    fmt.width = 640;
    fmt.height = 480;
    update_fmt_sizes();
  }

  void add_control(uint32_t id, const char* name, uint32_t type, int32_t min, int32_t max,
                   int32_t step, int32_t def) {
    FakeControl c;
    c.q.id = id;
    c.q.type = type;
    std::strncpy(reinterpret_cast<char*>(c.q.name), name, sizeof c.q.name - 1);
    c.q.minimum = min;
    c.q.maximum = max;
    c.q.step = step;
    c.q.default_value = def;
    c.value = def;
    controls[id] = c;
  }
  void unplug() {
    present = false;
    is_open = false;
    streaming = false;
  }
  void replug() { present = true; }

  // --- V4l2Device ---------------------------------------------------------------------
  std::string resolve(const std::string& path) override {
    open_attempt_ns.push_back(now);
    if (!present) return {};
    const auto it = nodes.find(path);
    return it == nodes.end() ? std::string() : it->second;
  }
  int open(const std::string&) override {
    if (!present) return -ENOENT;
    if (open_error != 0) return open_error;
    ++opens;
    is_open = true;
    return 0;
  }
  void close() override {
    is_open = false;
    streaming = false;
    queued.clear();
  }
  int wait_readable(std::chrono::milliseconds timeout) override {
    if (!present) return 1;  // uvcvideo wakes pollers on disconnect; DQBUF says ENODEV
    if (streaming && !queued.empty() && !pending.empty()) {
      now += 1 * kMs;
      return 1;
    }
    now += timeout.count() * kMs;
    return 0;
  }
  void* mmap(size_t length, int64_t offset) override {
    const size_t i = static_cast<size_t>(offset / 0x100000);
    if (i >= buffers.size() || length != buffers[i].size()) return nullptr;
    ++mapped;
    return buffers[i].data();
  }
  void munmap(void*, size_t) override { --mapped; }
  int64_t now_ns() override { return now; }
  void sleep_until(int64_t t_ns) override { now = std::max(now, t_ns); }

  int ioctl(unsigned long request, void* arg) override {
    if (!present || !is_open) return -ENODEV;
    switch (request) {
      case VIDIOC_QUERYCAP: {
        auto* cap = static_cast<v4l2_capability*>(arg);
        std::strcpy(reinterpret_cast<char*>(cap->driver), "uvcvideo");
        std::strcpy(reinterpret_cast<char*>(cap->card), "Fake UVC Camera");
        std::strcpy(reinterpret_cast<char*>(cap->bus_info), "usb-0000:00:14.0-1");
        cap->device_caps = metadata_only ? (V4L2_CAP_META_CAPTURE | V4L2_CAP_STREAMING)
                                         : (V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING);
        cap->capabilities = cap->device_caps | V4L2_CAP_DEVICE_CAPS;
        return 0;
      }
      case VIDIOC_ENUM_FMT: {
        auto* d = static_cast<v4l2_fmtdesc*>(arg);
        static const uint32_t formats[] = {V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_MJPEG};
        if (d->index >= 2) return -EINVAL;
        d->pixelformat = formats[d->index];
        return 0;
      }
      case VIDIOC_S_FMT: {
        auto* f = static_cast<v4l2_format*>(arg);
        if (streaming) return -EBUSY;
        const uint32_t pf = f->fmt.pix.pixelformat;
        fmt.pixelformat =
            (pf == V4L2_PIX_FMT_MJPEG || pf == V4L2_PIX_FMT_YUYV) ? pf : V4L2_PIX_FMT_YUYV;
        // uvcvideo picks the closest frame size the camera lists.
        const cv::Size want(int(f->fmt.pix.width), int(f->fmt.pix.height));
        cv::Size best = sizes[0];
        for (const auto& s : sizes) {
          if (std::abs(s.area() - want.area()) < std::abs(best.area() - want.area())) best = s;
        }
        fmt.width = uint32_t(best.width);
        fmt.height = uint32_t(best.height);
        fmt.field = V4L2_FIELD_NONE;
        update_fmt_sizes();
        f->fmt.pix = fmt;
        return 0;
      }
      case VIDIOC_ENUM_FRAMESIZES: {
        auto* fs = static_cast<v4l2_frmsizeenum*>(arg);
        if (fs->index >= sizes.size()) return -EINVAL;
        fs->type = V4L2_FRMSIZE_TYPE_DISCRETE;
        fs->discrete.width = uint32_t(sizes[fs->index].width);
        fs->discrete.height = uint32_t(sizes[fs->index].height);
        return 0;
      }
      case VIDIOC_G_FMT:
        static_cast<v4l2_format*>(arg)->fmt.pix = fmt;
        return 0;
      case VIDIOC_S_PARM: {
        auto* p = static_cast<v4l2_streamparm*>(arg);
        const auto& t = p->parm.capture.timeperframe;
        const double want = t.numerator ? double(t.denominator) / t.numerator : 30;
        // YUYV at 640x480 only reaches 30 FPS over USB 2.0; MJPEG does 60.
        const std::vector<int> rates = fmt.pixelformat == V4L2_PIX_FMT_MJPEG
                                           ? std::vector<int>{60, 30, 15}
                                           : std::vector<int>{30, 15};
        int best = rates[0];
        for (int r : rates) {
          if (std::abs(r - want) < std::abs(best - want)) best = r;
        }
        interval = {1, uint32_t(best)};
        p->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
        p->parm.capture.timeperframe = interval;
        return 0;
      }
      case VIDIOC_G_PARM: {
        auto* p = static_cast<v4l2_streamparm*>(arg);
        p->parm.capture.capability = V4L2_CAP_TIMEPERFRAME;
        p->parm.capture.timeperframe = interval;
        return 0;
      }
      case VIDIOC_QUERYCTRL: {
        auto* q = static_cast<v4l2_queryctrl*>(arg);
        if (q->id & V4L2_CTRL_FLAG_NEXT_CTRL) {
          const uint32_t after = q->id & ~(V4L2_CTRL_FLAG_NEXT_CTRL | V4L2_CTRL_FLAG_NEXT_COMPOUND);
          const auto it = controls.upper_bound(after);
          if (it == controls.end()) return -EINVAL;
          *q = it->second.q;
          return 0;
        }
        const auto it = controls.find(q->id);
        if (it == controls.end()) return -EINVAL;
        *q = it->second.q;
        return 0;
      }
      case VIDIOC_QUERYMENU: {
        auto* m = static_cast<v4l2_querymenu*>(arg);
        const char* name = nullptr;
        if (m->id == V4L2_CID_EXPOSURE_AUTO)
          name = m->index == 1 ? "Manual Mode" : m->index == 3 ? "Aperture Priority Mode" : nullptr;
        if (m->id == V4L2_CID_CAMERA_CLASS_BASE + 0x100) {
          static const char* leds[] = {"Off", "On", "Blink", "Auto"};
          name = m->index < 4 ? leds[m->index] : nullptr;
        }
        if (!name) return -EINVAL;
        std::strcpy(reinterpret_cast<char*>(m->name), name);
        return 0;
      }
      case VIDIOC_S_CTRL: {
        auto* c = static_cast<v4l2_control*>(arg);
        const auto it = controls.find(c->id);
        if (it == controls.end()) return -EINVAL;
        auto& ctl = it->second;
        if (c->value < ctl.q.minimum || c->value > ctl.q.maximum) return -ERANGE;
        if (c->id == V4L2_CID_EXPOSURE_ABSOLUTE &&
            controls[V4L2_CID_EXPOSURE_AUTO].value != V4L2_EXPOSURE_MANUAL) {
          return -EACCES;
        }
        // Values snap to the control's step, as the UVC driver does.
        ctl.value = ctl.q.minimum + (c->value - ctl.q.minimum) / ctl.q.step * ctl.q.step;
        return 0;
      }
      case VIDIOC_G_CTRL: {
        auto* c = static_cast<v4l2_control*>(arg);
        const auto it = controls.find(c->id);
        if (it == controls.end()) return -EINVAL;
        c->value = it->second.value;
        return 0;
      }
      case VIDIOC_REQBUFS: {
        auto* r = static_cast<v4l2_requestbuffers*>(arg);
        if (r->memory != V4L2_MEMORY_MMAP) return -EINVAL;
        queued.clear();
        buffers.assign(std::min<uint32_t>(r->count, 8), std::vector<uint8_t>(fmt.sizeimage));
        r->count = uint32_t(buffers.size());
        return 0;
      }
      case VIDIOC_QUERYBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        if (b->index >= buffers.size()) return -EINVAL;
        b->length = uint32_t(buffers[b->index].size());
        b->m.offset = b->index * 0x100000;
        return 0;
      }
      case VIDIOC_QBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        if (b->index >= buffers.size() || std::count(queued.begin(), queued.end(), b->index))
          return -EINVAL;
        queued.push_back(b->index);
        return 0;
      }
      case VIDIOC_DQBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        if (!streaming) return -EINVAL;
        if (queued.empty() || pending.empty()) return -EAGAIN;
        const uint32_t i = queued.front();
        queued.pop_front();
        const FakeFrame f = std::move(pending.front());
        pending.pop_front();
        const size_t n = std::min(f.bytes.size(), buffers[i].size());
        std::memcpy(buffers[i].data(), f.bytes.data(), n);
        b->index = i;
        b->bytesused = uint32_t(n);
        b->sequence = f.sequence;
        b->timestamp.tv_sec = f.t_ns / 1'000'000'000;
        b->timestamp.tv_usec = (f.t_ns % 1'000'000'000) / 1000;
        b->flags = (monotonic_timestamps ? V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC
                                         : V4L2_BUF_FLAG_TIMESTAMP_UNKNOWN) |
                   (f.error_flag ? V4L2_BUF_FLAG_ERROR : 0u);
        return 0;
      }
      case VIDIOC_STREAMON:
        if (buffers.empty()) return -EINVAL;
        streaming = true;
        ++streamons;
        return 0;
      case VIDIOC_STREAMOFF:
        streaming = false;
        queued.clear();
        return 0;
      default:
        return -ENOTTY;
    }
  }

 private:
  const std::vector<cv::Size> sizes = {{640, 480}, {320, 240}, {1280, 720}};
  void update_fmt_sizes() {
    if (fmt.pixelformat == V4L2_PIX_FMT_YUYV) {
      fmt.bytesperline = fmt.width * 2 + uint32_t(yuyv_padding);
      fmt.sizeimage = fmt.bytesperline * fmt.height;
    } else {
      fmt.bytesperline = 0;
      fmt.sizeimage = fmt.width * fmt.height;  // uvcvideo's MJPEG buffer bound
    }
  }
  std::vector<std::vector<uint8_t>> buffers;
  std::deque<uint32_t> queued;
};

struct Log {
  std::vector<std::string> lines;
  CaptureLog sink() {
    return [this](LogLevel, const std::string& m) { lines.push_back(m); };
  }
  bool contains(const std::string& s) const {
    return std::any_of(lines.begin(), lines.end(),
                       [&](const auto& l) { return l.find(s) != std::string::npos; });
  }
};

cv::Mat test_gray(cv::Size size) {
  cv::Mat img =
      cv::imread(std::string(STEREOFLOW_OPENCV_DATA_DIR) + "/baboon.jpg", cv::IMREAD_GRAYSCALE);
  if (img.empty()) {  // a textured pattern serves as well for these tests
    img.create(size, CV_8UC1);
    cv::randu(img, 0, 256);
    cv::GaussianBlur(img, img, cv::Size(5, 5), 1.5);
  }
  cv::resize(img, img, size);
  return img;
}

std::vector<uint8_t> jpeg_of(const cv::Mat& gray) {
  std::vector<uint8_t> out;
  cv::imencode(".jpg", gray, out, {cv::IMWRITE_JPEG_QUALITY, 90});
  return out;
}

std::vector<uint8_t> yuyv_of(const cv::Mat& gray, int padding) {
  const size_t stride = size_t(gray.cols) * 2 + size_t(padding);
  std::vector<uint8_t> out(stride * size_t(gray.rows), 128);
  for (int r = 0; r < gray.rows; ++r) {
    for (int c = 0; c < gray.cols; ++c) out[r * stride + 2 * c] = gray.at<uint8_t>(r, c);
  }
  return out;
}

SourceConfig camera_config(const std::string& device = "/dev/video2") {
  SourceConfig c;
  c.kind = SourceKind::kV4l2;
  c.device = device;
  c.width = 640;
  c.height = 480;
  c.fps = 60;
  return c;
}

struct Rig {
  FakeUvcDevice* dev;
  Log log;
  std::unique_ptr<V4l2Camera> cam;
  explicit Rig(SourceConfig cfg = camera_config(), std::function<void(FakeUvcDevice&)> setup = {}) {
    auto d = std::make_unique<FakeUvcDevice>();
    dev = d.get();
    if (setup) setup(*dev);
    cam = std::make_unique<V4l2Camera>(cfg, std::move(d), log.sink());
  }
  void push_jpeg(const std::vector<uint8_t>& jpeg, uint32_t seq) {
    dev->pending.push_back({jpeg, seq, 5'000'000'000 + int64_t(seq) * 16'666'667, false});
  }
};

constexpr std::chrono::milliseconds kWait{50};

// Calls next() as a capture thread would until `until_ns` of fake time: every call returns
// within its timeout and the camera stays down. Then the reopen attempts after attempt `first`
// must be `gaps_ms` apart (the last gap repeating), each within one call's timeout.
void expect_reopens_while_down(Rig& rig, int64_t until_ns, size_t first,
                               const std::vector<int64_t>& gaps_ms) {
  CapturedFrame f;
  while (rig.dev->now < until_ns) {
    const int64_t before = rig.dev->now;
    EXPECT_FALSE(rig.cam->next(f, kWait));
    EXPECT_LE(rig.dev->now - before, kWait.count() * kMs);
    EXPECT_EQ(rig.cam->state(), SourceState::kDown);
  }
  const auto& at = rig.dev->open_attempt_ns;
  ASSERT_GE(at.size(), first + gaps_ms.size() + 1);
  for (size_t i = first + 1; i < at.size(); ++i) {
    const int64_t want = gaps_ms[std::min(i - first - 1, gaps_ms.size() - 1)] * kMs;
    EXPECT_GE(at[i] - at[i - 1], want) << "gap " << i;
    EXPECT_LE(at[i] - at[i - 1], want + kWait.count() * kMs) << "gap " << i;
  }
}

TEST(V4l2Camera, PrefersMjpegAndReportsWhatTheDriverGave) {
  SourceConfig cfg = camera_config();
  cfg.width = 650;  // not a size the camera lists: the driver snaps it
  cfg.height = 470;
  Rig rig(cfg);
  const auto jpeg = jpeg_of(test_gray({640, 480}));
  rig.push_jpeg(jpeg, 0);
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  const V4l2Format fmt = rig.cam->format();
  EXPECT_EQ(fmt.pixel_format, V4L2_PIX_FMT_MJPEG);
  EXPECT_EQ(fmt.width, 640);
  EXPECT_EQ(fmt.height, 480);
  EXPECT_DOUBLE_EQ(fmt.fps, 60.0);
  EXPECT_TRUE(rig.log.contains("requested 650x470 MJPG, driver gave 640x480 MJPG"))
      << rig.log.lines[0];
  EXPECT_TRUE(rig.log.contains("offered: YUYV MJPG; sizes: 640x480 320x240 1280x720"));
  EXPECT_EQ(rig.cam->state(), SourceState::kStreaming);
}

TEST(V4l2Camera, ConfiguredYuyvIsUsedAndTheLowerRateReadBack) {
  SourceConfig cfg = camera_config();
  cfg.pixel_format = "YUYV";
  Rig rig(cfg, [](FakeUvcDevice& d) { d.yuyv_padding = 64; });
  const cv::Mat gray = test_gray({640, 480});
  rig.dev->pending.push_back({yuyv_of(gray, 64), 0, 7'000'000'000, false});
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  EXPECT_EQ(rig.cam->format().pixel_format, V4L2_PIX_FMT_YUYV);
  EXPECT_EQ(rig.cam->format().bytes_per_line, 640u * 2 + 64);
  EXPECT_DOUBLE_EQ(rig.cam->format().fps, 30.0);
  EXPECT_TRUE(rig.log.contains("requested 60 fps, driver gave 30 fps"));
  ASSERT_EQ(f.gray.size(), gray.size());
  EXPECT_EQ(cv::norm(f.gray, gray, cv::NORM_INF), 0.0);  // Y is taken as is
}

TEST(V4l2Camera, UnsupportedRequestedFormatFallsBackToMjpeg) {
  SourceConfig cfg = camera_config();
  cfg.pixel_format = "GREY";  // decodable, but this camera does not list it
  Rig rig(cfg);
  rig.push_jpeg(jpeg_of(test_gray({640, 480})), 0);
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  EXPECT_EQ(rig.cam->format().pixel_format, V4L2_PIX_FMT_MJPEG);
  EXPECT_TRUE(rig.log.contains("pixel_format GREY is not offered"));
}

TEST(V4l2Camera, ControlsAreAppliedAutoModesFirstAndReadBack) {
  SourceConfig cfg = camera_config();
  // Map order is alphabetical; "exposure_time_us" would come before "exposure": the camera
  // must still switch to manual exposure first or the driver refuses the time (EACCES).
  cfg.controls = {
      {"exposure_time_us", "10000"}, {"exposure", "manual"},   {"gain", "250"}, {"brightness", "7"},
      {"led1_mode", "Off"},          {"focus_absolute", "10"}, {"Gain", "x"}};
  Rig rig(cfg);
  rig.push_jpeg(jpeg_of(test_gray({640, 480})), 0);
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  auto& ctl = rig.dev->controls;
  EXPECT_EQ(ctl[V4L2_CID_EXPOSURE_AUTO].value, V4L2_EXPOSURE_MANUAL);
  EXPECT_EQ(ctl[V4L2_CID_EXPOSURE_ABSOLUTE].value, 100);  // 10000 µs in 100 µs units
  EXPECT_EQ(ctl[V4L2_CID_GAIN].value, 100);               // clamped to the range
  EXPECT_EQ(ctl[V4L2_CID_BRIGHTNESS].value, 6);           // snapped to the step by the driver
  EXPECT_EQ(ctl[V4L2_CID_CAMERA_CLASS_BASE + 0x100].value,
            0);  // found by driver name, menu item by name
  const auto applied = rig.cam->applied_controls();
  const auto find = [&](const std::string& n) {
    return *std::find_if(applied.begin(), applied.end(),
                         [&](const AppliedControl& a) { return a.name == n; });
  };
  EXPECT_EQ(find("brightness").requested, 7);
  EXPECT_EQ(find("brightness").applied, 6);
  EXPECT_EQ(find("gain").requested, 100);
  EXPECT_TRUE(rig.log.contains("control brightness: requested 7, applied 6"));
  EXPECT_TRUE(rig.log.contains("control gain: 250 is outside [0, 100]"));
  EXPECT_TRUE(rig.log.contains("control focus_absolute: the camera has no such control"));
  EXPECT_TRUE(rig.log.contains("control Gain: cannot use value 'x'"));
}

TEST(V4l2Camera, AutoExposureIsTheModeTheCameraOffers) {
  SourceConfig cfg = camera_config();
  cfg.controls = {{"exposure", "auto"}};
  Rig rig(cfg);
  rig.dev->controls[V4L2_CID_EXPOSURE_AUTO].value = V4L2_EXPOSURE_MANUAL;
  rig.push_jpeg(jpeg_of(test_gray({640, 480})), 0);
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  // The fake lists "Aperture Priority Mode" (3), as UVC cameras do, and no full auto (0).
  EXPECT_EQ(rig.dev->controls[V4L2_CID_EXPOSURE_AUTO].value, V4L2_EXPOSURE_APERTURE_PRIORITY);
}

TEST(V4l2Camera, FramesCarryKernelTimestampsAndSequenceGapsCountAsDrops) {
  Rig rig;
  const cv::Mat gray = test_gray({640, 480});
  const auto jpeg = jpeg_of(gray);
  for (uint32_t s : {0u, 1u, 2u, 5u, 6u, 10u}) rig.push_jpeg(jpeg, s);
  const cv::Mat ref = cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE);
  std::vector<uint64_t> seqs;
  CapturedFrame f;
  while (rig.cam->next(f, kWait)) {
    seqs.push_back(f.sequence);
    EXPECT_EQ(f.t_ns, 5'000'000'000 + int64_t(f.sequence) * 16'666'667 / 1000 * 1000);
    EXPECT_LE(cv::norm(f.gray, ref, cv::NORM_INF), 2.0);
  }
  EXPECT_EQ(seqs, (std::vector<uint64_t>{0, 1, 2, 5, 6, 10}));
  EXPECT_EQ(rig.cam->dropped(), 2u + 3u);
  EXPECT_EQ(rig.cam->state(), SourceState::kStreaming);  // a timeout alone is not a failure
}

TEST(V4l2Camera, CorruptFramesAreDroppedAndCounted) {
  Rig rig;
  const auto jpeg = jpeg_of(test_gray({640, 480}));
  rig.push_jpeg(jpeg, 0);
  rig.push_jpeg(std::vector<uint8_t>(jpeg.begin(), jpeg.begin() + 50), 1);  // truncated header
  rig.dev->pending.push_back({jpeg, 2, 6'000'000'000, true});               // driver flagged error
  rig.push_jpeg(jpeg, 3);
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  EXPECT_EQ(f.sequence, 0u);
  ASSERT_TRUE(rig.cam->next(f, kWait));
  EXPECT_EQ(f.sequence, 3u);
  EXPECT_EQ(rig.cam->corrupt_frames(), 2u);
  EXPECT_EQ(rig.cam->dropped(), 2u);
}

TEST(V4l2Camera, NonMonotonicDriverTimestampsFallBackToDequeueTime) {
  Rig rig(camera_config(), [](FakeUvcDevice& d) { d.monotonic_timestamps = false; });
  rig.push_jpeg(jpeg_of(test_gray({640, 480})), 0);
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  EXPECT_EQ(f.t_ns, rig.dev->now);
  EXPECT_TRUE(rig.log.contains("not CLOCK_MONOTONIC"));
}

TEST(V4l2Camera, ByPathNameIsResolvedAndBothNamesReported) {
  const std::string by_path = "/dev/v4l/by-path/pci-0000:00:14.0-usb-0:1:1.0-video-index0";
  Rig rig(camera_config(by_path));
  rig.push_jpeg(jpeg_of(test_gray({640, 480})), 0);
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  EXPECT_EQ(rig.cam->name(), by_path + " (/dev/video2)");
}

TEST(V4l2Camera, MetadataNodeIsRefused) {
  Rig rig(camera_config(), [](FakeUvcDevice& d) { d.metadata_only = true; });
  CapturedFrame f;
  EXPECT_FALSE(rig.cam->next(f, kWait));
  EXPECT_EQ(rig.cam->state(), SourceState::kDown);
  EXPECT_TRUE(rig.log.contains("metadata"));
  EXPECT_FALSE(rig.dev->is_open);
}

TEST(V4l2Camera, UnplugGoesDownReopensWithBackoffAndResumes) {
  SourceConfig cfg = camera_config();
  cfg.controls = {{"gain", "40"}};
  Rig rig(cfg);
  const auto jpeg = jpeg_of(test_gray({640, 480}));
  for (uint32_t s = 0; s < 3; ++s) rig.push_jpeg(jpeg, s);
  CapturedFrame f;
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(rig.cam->next(f, kWait));
  EXPECT_EQ(f.sequence, 2u);
  ASSERT_EQ(rig.dev->open_attempt_ns.size(), 1u);

  rig.dev->unplug();
  rig.dev->controls[V4L2_CID_GAIN].value = 0;  // a power-cycled camera forgets its settings
  const int64_t t_unplug = rig.dev->now;
  EXPECT_FALSE(rig.cam->next(f, kWait));
  EXPECT_EQ(rig.cam->state(), SourceState::kDown);
  EXPECT_EQ(rig.dev->mapped, 0);  // buffers were unmapped
  EXPECT_TRUE(rig.log.contains("unplugged"));

  // The absent node is looked for after 0.1, 0.2, 0.4 s and then every 0.5 s (the backoff,
  // capped while the node is absent: a replugged camera is back soon).
  expect_reopens_while_down(rig, t_unplug + 20'000 * kMs, 1, {200, 400, 500});
  EXPECT_TRUE(rig.log.contains("not present"));

  rig.dev->replug();
  for (uint32_t s = 0; s < 2; ++s) rig.push_jpeg(jpeg, s);  // the driver's count restarts
  bool got = false;
  for (int i = 0; i < 200 && !got; ++i) got = rig.cam->next(f, kWait);
  ASSERT_TRUE(got);
  EXPECT_EQ(rig.cam->state(), SourceState::kStreaming);
  EXPECT_EQ(f.sequence, 3u);  // numbering continues across the reopen
  EXPECT_EQ(rig.cam->stream_starts(), 2u);
  EXPECT_EQ(rig.dev->controls[V4L2_CID_GAIN].value, 40);  // controls re-applied
  EXPECT_EQ(rig.cam->dropped(), 0u);
  ASSERT_TRUE(rig.cam->next(f, kWait));
  EXPECT_EQ(f.sequence, 4u);
}

TEST(V4l2Camera, AFailingOpenBacksOffToTheMaximumDelay) {
  // The node is there but cannot be opened (another program streams from it): reopen attempts
  // follow 0.1, 0.2, 0.4, ... s capped at reconnect_max_s (5 s).
  Rig rig(camera_config(), [](FakeUvcDevice& d) { d.open_error = -EBUSY; });
  CapturedFrame f;
  expect_reopens_while_down(rig, rig.dev->now + 20'000 * kMs, 0,
                            {100, 200, 400, 800, 1600, 3200, 5000});
  EXPECT_TRUE(rig.log.contains("cannot open"));
  rig.dev->open_error = 0;
  rig.push_jpeg(jpeg_of(test_gray({640, 480})), 0);
  bool got = false;
  for (int i = 0; i < 200 && !got; ++i) got = rig.cam->next(f, kWait);
  EXPECT_TRUE(got);
}

TEST(V4l2Camera, StalledStreamIsReopened) {
  SourceConfig cfg = camera_config();
  cfg.stall_timeout_s = 0.5;
  Rig rig(cfg);
  const auto jpeg = jpeg_of(test_gray({640, 480}));
  rig.push_jpeg(jpeg, 0);
  CapturedFrame f;
  ASSERT_TRUE(rig.cam->next(f, kWait));
  // No more frames arrive: short timeouts are not failures until the stall timeout passes.
  const int64_t t_last = rig.dev->now;
  while (rig.dev->now < t_last + 450 * kMs) {
    EXPECT_FALSE(rig.cam->next(f, kWait));
    EXPECT_EQ(rig.cam->state(), SourceState::kStreaming);
  }
  for (int i = 0; i < 3 && rig.cam->state() == SourceState::kStreaming; ++i)
    rig.cam->next(f, kWait);
  EXPECT_EQ(rig.cam->state(), SourceState::kDown);
  EXPECT_LE(rig.dev->now, t_last + 550 * kMs);
  EXPECT_TRUE(rig.log.contains("stalled"));
  rig.push_jpeg(jpeg, 0);
  bool got = false;
  for (int i = 0; i < 20 && !got; ++i) got = rig.cam->next(f, kWait);
  EXPECT_TRUE(got);
  EXPECT_EQ(rig.dev->streamons, 2);
}

TEST(V4l2Camera, GapCountingRestartsWithEachStream) {
  SourceConfig cfg = camera_config();
  cfg.stall_timeout_s = 0.2;
  Rig rig(cfg);
  const auto jpeg = jpeg_of(test_gray({320, 240}));
  for (uint32_t s = 0; s < 6; ++s) rig.push_jpeg(jpeg, s);
  CapturedFrame f;
  for (int i = 0; i < 6; ++i) ASSERT_TRUE(rig.cam->next(f, kWait));
  while (rig.cam->state() != SourceState::kDown) rig.cam->next(f, kWait);  // stall -> reopen
  // The new stream's count starts low again (here at 1): no phantom gap against the old 5,
  // and a real gap (2 -> 4) in the new stream still counts.
  for (uint32_t s : {1u, 2u, 4u}) rig.push_jpeg(jpeg, s);
  std::vector<uint64_t> seqs;
  for (int i = 0; i < 40 && seqs.size() < 3; ++i) {
    if (rig.cam->next(f, kWait)) seqs.push_back(f.sequence);
  }
  EXPECT_EQ(seqs, (std::vector<uint64_t>{6, 7, 9}));
  EXPECT_EQ(rig.cam->dropped(), 1u);
}

TEST(V4l2Camera, MissingCameraAtStartIsDownNotAnError) {
  Rig rig(camera_config("/dev/v4l/by-id/usb-nothing-video-index0"));
  CapturedFrame f;
  EXPECT_FALSE(rig.cam->next(f, kWait));
  EXPECT_EQ(rig.cam->state(), SourceState::kDown);
  EXPECT_EQ(rig.dev->opens, 0);
}

}  // namespace
}  // namespace stereoflow
