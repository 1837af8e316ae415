#include "daemon/capture/v4l2_camera.hpp"

#include <linux/videodev2.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <optional>
#include <sstream>

namespace stereoflow {
namespace {

constexpr int64_t kNsPerS = 1'000'000'000;
// While the device node is absent it is looked for at least this often, however long the
// backoff has grown: looking costs a stat(), and a replugged camera is back within it.
constexpr int64_t kAbsentPollNs = 500'000'000;

int64_t seconds_to_ns(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

std::string errno_text(int negative_errno) { return std::strerror(-negative_errno); }

// Lower case, every run of non-alphanumerics becomes one '_': "Exposure, Auto" ->
// "exposure_auto". This is how configured names are matched to driver control names.
std::string normalize_name(const std::string& text) {
  std::string out;
  for (const char c : text) {
    if (std::isalnum(static_cast<unsigned char>(c))) {
      out += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    } else if (!out.empty() && out.back() != '_') {
      out += '_';
    }
  }
  while (!out.empty() && out.back() == '_') out.pop_back();
  return out;
}

// Stable names for the standard controls. Kernel control names changed between versions
// ("Exposure (Absolute)" became "Exposure Time, Absolute"), so the common ones are matched
// by id; anything else is matched against the names the driver reports.
struct ControlAlias {
  const char* name;
  uint32_t id;
};
constexpr ControlAlias kControlAliases[] = {
    {"brightness", V4L2_CID_BRIGHTNESS},
    {"contrast", V4L2_CID_CONTRAST},
    {"saturation", V4L2_CID_SATURATION},
    {"hue", V4L2_CID_HUE},
    {"gamma", V4L2_CID_GAMMA},
    {"gain", V4L2_CID_GAIN},
    {"sharpness", V4L2_CID_SHARPNESS},
    {"backlight_compensation", V4L2_CID_BACKLIGHT_COMPENSATION},
    {"power_line_frequency", V4L2_CID_POWER_LINE_FREQUENCY},
    {"white_balance_automatic", V4L2_CID_AUTO_WHITE_BALANCE},
    {"white_balance_temperature_auto", V4L2_CID_AUTO_WHITE_BALANCE},
    {"white_balance_temperature", V4L2_CID_WHITE_BALANCE_TEMPERATURE},
    {"exposure", V4L2_CID_EXPOSURE_AUTO},
    {"exposure_auto", V4L2_CID_EXPOSURE_AUTO},
    {"auto_exposure", V4L2_CID_EXPOSURE_AUTO},
    {"exposure_time_us", V4L2_CID_EXPOSURE_ABSOLUTE},
    {"exposure_absolute", V4L2_CID_EXPOSURE_ABSOLUTE},
    {"exposure_time_absolute", V4L2_CID_EXPOSURE_ABSOLUTE},
    {"exposure_auto_priority", V4L2_CID_EXPOSURE_AUTO_PRIORITY},
    {"exposure_dynamic_framerate", V4L2_CID_EXPOSURE_AUTO_PRIORITY},
    {"focus_auto", V4L2_CID_FOCUS_AUTO},
    {"focus_automatic_continuous", V4L2_CID_FOCUS_AUTO},
    {"focus_absolute", V4L2_CID_FOCUS_ABSOLUTE},
    {"zoom_absolute", V4L2_CID_ZOOM_ABSOLUTE},
};

std::optional<int64_t> parse_integer(const std::string& text) {
  if (text.empty()) return std::nullopt;
  size_t used = 0;
  try {
    const long long v = std::stoll(text, &used, 0);
    if (used == text.size()) return v;
  } catch (const std::exception&) {
  }
  return std::nullopt;
}

std::optional<int64_t> parse_number_rounded(const std::string& text) {
  size_t used = 0;
  try {
    const double v = std::stod(text, &used);
    if (used == text.size() && std::isfinite(v)) return std::llround(v);
  } catch (const std::exception&) {
  }
  return std::nullopt;
}

bool is_mjpeg(uint32_t f) { return f == V4L2_PIX_FMT_MJPEG || f == V4L2_PIX_FMT_JPEG; }
bool is_supported(uint32_t f) {
  return is_mjpeg(f) || f == V4L2_PIX_FMT_YUYV || f == V4L2_PIX_FMT_GREY;
}

}  // namespace

std::string fourcc_to_string(uint32_t code) {
  std::string s(4, ' ');
  for (int i = 0; i < 4; ++i) {
    const char c = static_cast<char>((code >> (8 * i)) & 0xFF);
    s[i] = std::isprint(static_cast<unsigned char>(c)) ? c : '?';
  }
  return s;
}

V4l2Camera::V4l2Camera(const SourceConfig& config, std::unique_ptr<V4l2Device> device,
                       CaptureLog log)
    : config_(config), dev_(std::move(device)), log_(std::move(log)) {
  if (!log_) log_ = stderr_capture_log();
  config_.buffer_count = std::clamp(config_.buffer_count, 2, 32);
  backoff_ns_ = seconds_to_ns(config_.reconnect_min_s);
}

V4l2Camera::~V4l2Camera() {
  if (open_) stop("closing", false);
}

std::string V4l2Camera::name() const {
  std::lock_guard lock(info_mutex_);
  if (node_.empty() || node_ == config_.device) return config_.device;
  return config_.device + " (" + node_ + ")";
}

V4l2Format V4l2Camera::format() const {
  std::lock_guard lock(info_mutex_);
  return format_;
}

std::vector<AppliedControl> V4l2Camera::applied_controls() const {
  std::lock_guard lock(info_mutex_);
  return controls_;
}

void V4l2Camera::log(LogLevel level, const std::string& message) const {
  log_(level, "camera " + config_.device + ": " + message);
}

bool V4l2Camera::next(CapturedFrame& out, std::chrono::milliseconds timeout) {
  const int64_t deadline_ns = dev_->now_ns() + timeout.count() * 1'000'000;
  if (!open_) {
    if (dev_->now_ns() < retry_at_ns_) {
      // Down and backing off: wait out the caller's timeout (or the backoff, if shorter) so
      // a capture thread calling next() in a loop does not spin.
      dev_->sleep_until(std::min(deadline_ns, retry_at_ns_));
      if (dev_->now_ns() < retry_at_ns_) return false;
    }
    if (!open_and_start()) return false;
  }

  for (;;) {
    const int64_t now = dev_->now_ns();
    // A UVC camera needs up to a second or two before its first frame.
    const int64_t stall_ns = have_frame_in_stream_
                                 ? seconds_to_ns(config_.stall_timeout_s)
                                 : std::max(seconds_to_ns(config_.stall_timeout_s), 3 * kNsPerS);
    const int64_t stall_at = last_frame_ns_ + stall_ns;
    if (now >= stall_at) {
      stop("no frame for " + std::to_string((now - last_frame_ns_) / 1'000'000) +
               " ms (stream stalled); reopening",
           true);
      return false;
    }
    if (now >= deadline_ns) return false;
    const int64_t wait_ns = std::min(deadline_ns, stall_at) - now;
    const int r = dev_->wait_readable(std::chrono::milliseconds((wait_ns + 999'999) / 1'000'000));
    if (r < 0) {
      stop("waiting for a frame failed: " + errno_text(r) + "; reopening", true);
      return false;
    }
    if (r == 0) continue;

    v4l2_buffer buf{};
    buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = V4L2_MEMORY_MMAP;
    const int dq = dev_->ioctl(VIDIOC_DQBUF, &buf);
    if (dq == -EAGAIN) continue;
    if (dq < 0) {
      stop(std::string(dq == -ENODEV ? "unplugged" : "VIDIOC_DQBUF failed") + " (" +
               errno_text(dq) + "); reopening",
           true);
      return false;
    }
    const bool ok = buf.index < buffers_.size() && convert(buf, out);
    // Requeue at once: the frame has been copied out, and the driver needs the buffer back
    // to keep capturing.
    const int q = dev_->ioctl(VIDIOC_QBUF, &buf);
    if (q < 0) {
      stop("VIDIOC_QBUF failed (" + errno_text(q) + "); reopening", true);
      return false;
    }
    if (ok) return true;
  }
}

bool V4l2Camera::convert(const v4l2_buffer& buf, CapturedFrame& out) {
  const int64_t now = dev_->now_ns();
  last_frame_ns_ = now;  // a flagged frame still shows the stream is alive

  // Sequence gaps are frames the driver dropped because no buffer was queued.
  if (have_frame_in_stream_) {
    if (buf.sequence > last_driver_seq_ + 1) dropped_ += buf.sequence - last_driver_seq_ - 1;
    if (buf.sequence > last_driver_seq_) last_driver_seq_ = buf.sequence;
  } else {
    // A new stream restarts the driver's count; keep our numbers increasing across reopens.
    sequence_base_ = static_cast<int64_t>(next_sequence_) - static_cast<int64_t>(buf.sequence);
    last_driver_seq_ = buf.sequence;
    have_frame_in_stream_ = true;
    // Pairing compares these times across the two cameras, so say what they mean.
    const bool mono =
        (buf.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
    const bool soe = (buf.flags & V4L2_BUF_FLAG_TSTAMP_SRC_MASK) == V4L2_BUF_FLAG_TSTAMP_SRC_SOE;
    log(LogLevel::kInfo, std::string("first frame; timestamps: ") +
                             (mono ? "kernel CLOCK_MONOTONIC" : "dequeue time") +
                             (mono ? (soe ? ", start of exposure" : ", end of frame") : ""));
    backoff_ns_ = seconds_to_ns(config_.reconnect_min_s);
    state_ = SourceState::kStreaming;
  }

  if ((buf.flags & V4L2_BUF_FLAG_ERROR) || buf.bytesused == 0) {
    ++dropped_;
    ++corrupt_;
    return false;
  }
  const auto* data = static_cast<const uint8_t*>(buffers_[buf.index].data);
  const size_t used = std::min<size_t>(buf.bytesused, buffers_[buf.index].length);
  bool ok = false;
  if (is_mjpeg(format_.pixel_format)) {
    ok = mjpeg_.decode({data, used}, out.gray);
    if (!ok && corrupt_ < 10)
      log(LogLevel::kWarning, std::string("dropping frame: ") + mjpeg_.last_error());
  } else {
    const size_t bpl = format_.bytes_per_line;
    const size_t min_bpl =
        size_t(format_.width) * (format_.pixel_format == V4L2_PIX_FMT_YUYV ? 2 : 1);
    if (bpl >= min_bpl && used >= bpl * size_t(format_.height - 1) + min_bpl) {
      if (format_.pixel_format == V4L2_PIX_FMT_YUYV) {
        yuyv_to_gray(data, format_.width, format_.height, bpl, out.gray);
      } else {
        grey_to_gray(data, format_.width, format_.height, bpl, out.gray);
      }
      ok = true;
    }
  }
  if (!ok) {
    ++dropped_;
    ++corrupt_;
    return false;
  }
  if (!warned_size_ && (out.gray.cols != format_.width || out.gray.rows != format_.height)) {
    warned_size_ = true;
    log(LogLevel::kWarning, "frames decode to " + std::to_string(out.gray.cols) + "x" +
                                std::to_string(out.gray.rows) + ", not the negotiated size");
  }

  if ((buf.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC) {
    out.t_ns = int64_t{buf.timestamp.tv_sec} * kNsPerS + int64_t{buf.timestamp.tv_usec} * 1000;
  } else {
    if (!warned_timestamp_) {
      warned_timestamp_ = true;
      log(LogLevel::kWarning,
          "driver timestamps are not CLOCK_MONOTONIC; using the dequeue time instead");
    }
    out.t_ns = now;
  }
  out.sequence = static_cast<uint64_t>(sequence_base_ + int64_t{buf.sequence});
  next_sequence_ = out.sequence + 1;
  return true;
}

bool V4l2Camera::open_and_start() {
  const std::string node = dev_->resolve(config_.device);
  if (node.empty()) {
    if (!reported_missing_) log(LogLevel::kWarning, "not present; retrying with backoff");
    reported_missing_ = true;
    absent_ = true;
    mark_down();
    retry_at_ns_ = std::min(retry_at_ns_, dev_->now_ns() + kAbsentPollNs);
    return false;
  }
  {
    std::lock_guard lock(info_mutex_);
    node_ = node;
  }
  const int r = dev_->open(node);
  if (r < 0) {
    log(LogLevel::kError, "cannot open " + node + ": " + errno_text(r) +
                              (r == -EACCES ? " (is the user in the video group?)" : ""));
    mark_down();
    return false;
  }
  open_ = true;
  reported_missing_ = false;
  absent_ = false;

  v4l2_capability cap{};
  if (const int q = dev_->ioctl(VIDIOC_QUERYCAP, &cap); q < 0) {
    stop(node + " is not a V4L2 device: " + errno_text(q), true);
    return false;
  }
  const uint32_t caps =
      (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
  if (!(caps & V4L2_CAP_VIDEO_CAPTURE) || !(caps & V4L2_CAP_STREAMING)) {
    stop(node +
             " cannot stream video capture (a UVC camera's second node carries metadata "
             "only; use the first)",
         true);
    return false;
  }
  log(LogLevel::kInfo, "opened " + node + ": " + reinterpret_cast<const char*>(cap.card) +
                           " (driver " + reinterpret_cast<const char*>(cap.driver) + ", bus " +
                           reinterpret_cast<const char*>(cap.bus_info) + ")");
  if (!negotiate_format()) return false;
  negotiate_frame_rate();
  apply_controls();
  if (!start_streaming()) return false;
  ++stream_starts_;
  state_ = SourceState::kStarting;
  stream_start_ns_ = dev_->now_ns();
  last_frame_ns_ = stream_start_ns_;
  have_frame_in_stream_ = false;
  return true;
}

bool V4l2Camera::negotiate_format() {
  std::vector<uint32_t> offered;
  for (uint32_t i = 0; i < 64; ++i) {
    v4l2_fmtdesc d{};
    d.index = i;
    d.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (dev_->ioctl(VIDIOC_ENUM_FMT, &d) < 0) break;
    offered.push_back(d.pixelformat);
  }
  std::string offered_text;
  for (const uint32_t f : offered)
    offered_text += (offered_text.empty() ? "" : " ") + fourcc_to_string(f);

  uint32_t wanted = 0;
  const auto has = [&](uint32_t f) {
    return std::find(offered.begin(), offered.end(), f) != offered.end();
  };
  if (config_.pixel_format != "auto" && !config_.pixel_format.empty()) {
    std::string code = config_.pixel_format;
    code.resize(4, ' ');
    const uint32_t f = fourcc(code[0], code[1], code[2], code[3]);
    if (!is_supported(f)) {
      log(LogLevel::kError,
          "pixel_format " + config_.pixel_format +
              " cannot be decoded (MJPG, YUYV, GREY can); choosing automatically");
    } else if (!has(f)) {
      log(LogLevel::kError, "pixel_format " + config_.pixel_format + " is not offered (offered: " +
                                offered_text + "); choosing automatically");
    } else {
      wanted = f;
    }
  }
  if (wanted == 0) {
    // MJPEG first: two 640x480 YUYV streams at 60 FPS do not fit through USB 2.0.
    for (const uint32_t f :
         {V4L2_PIX_FMT_MJPEG, V4L2_PIX_FMT_JPEG, V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_GREY}) {
      if (has(f)) {
        wanted = f;
        break;
      }
    }
  }
  if (wanted == 0) {
    stop("offers no format stereoflow decodes (offered: " + offered_text + ")", true);
    return false;
  }

  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  fmt.fmt.pix.width = static_cast<uint32_t>(config_.width);
  fmt.fmt.pix.height = static_cast<uint32_t>(config_.height);
  fmt.fmt.pix.pixelformat = wanted;
  fmt.fmt.pix.field = V4L2_FIELD_NONE;
  if (const int r = dev_->ioctl(VIDIOC_S_FMT, &fmt); r < 0) {
    stop("VIDIOC_S_FMT failed: " + errno_text(r), true);
    return false;
  }
  v4l2_format got{};
  got.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (const int r = dev_->ioctl(VIDIOC_G_FMT, &got); r < 0) {
    stop("VIDIOC_G_FMT failed: " + errno_text(r), true);
    return false;
  }
  V4l2Format f;
  f.pixel_format = got.fmt.pix.pixelformat;
  f.width = static_cast<int>(got.fmt.pix.width);
  f.height = static_cast<int>(got.fmt.pix.height);
  f.bytes_per_line = got.fmt.pix.bytesperline;
  f.size_image = got.fmt.pix.sizeimage;
  if (!is_supported(f.pixel_format) || f.width <= 0 || f.height <= 0) {
    stop("driver switched to " + fourcc_to_string(f.pixel_format) +
             ", which stereoflow cannot decode",
         true);
    return false;
  }
  if (f.bytes_per_line == 0) {
    f.bytes_per_line =
        static_cast<uint32_t>(f.width * (f.pixel_format == V4L2_PIX_FMT_YUYV ? 2 : 1));
  }
  {
    std::lock_guard lock(info_mutex_);
    format_ = f;
  }
  const bool adjusted =
      f.width != config_.width || f.height != config_.height || f.pixel_format != wanted;
  std::string sizes_text;
  if (adjusted) {
    // Say which sizes would have been exact, so the configuration can be fixed.
    for (uint32_t i = 0; i < 64; ++i) {
      v4l2_frmsizeenum fs{};
      fs.index = i;
      fs.pixel_format = f.pixel_format;
      if (dev_->ioctl(VIDIOC_ENUM_FRAMESIZES, &fs) < 0 || fs.type != V4L2_FRMSIZE_TYPE_DISCRETE)
        break;
      sizes_text += (sizes_text.empty() ? "; sizes: " : " ") + std::to_string(fs.discrete.width) +
                    "x" + std::to_string(fs.discrete.height);
    }
  }
  log(adjusted ? LogLevel::kWarning : LogLevel::kInfo,
      "format: requested " + std::to_string(config_.width) + "x" + std::to_string(config_.height) +
          " " + fourcc_to_string(wanted) + ", driver gave " + std::to_string(f.width) + "x" +
          std::to_string(f.height) + " " + fourcc_to_string(f.pixel_format) +
          " (offered: " + offered_text + sizes_text + ")");
  return true;
}

void V4l2Camera::negotiate_frame_rate() {
  v4l2_streamparm parm{};
  parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (config_.fps > 0) {
    // A fraction in milliseconds of a frame keeps 29.97 and friends exact enough.
    parm.parm.capture.timeperframe.numerator = 1000;
    parm.parm.capture.timeperframe.denominator =
        static_cast<uint32_t>(std::llround(config_.fps * 1000));
    if (const int r = dev_->ioctl(VIDIOC_S_PARM, &parm); r < 0) {
      log(LogLevel::kWarning, "cannot set the frame rate (VIDIOC_S_PARM: " + errno_text(r) + ")");
    }
  }
  v4l2_streamparm got{};
  got.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  double fps = 0;
  if (dev_->ioctl(VIDIOC_G_PARM, &got) == 0 && got.parm.capture.timeperframe.numerator != 0) {
    fps =
        double(got.parm.capture.timeperframe.denominator) / got.parm.capture.timeperframe.numerator;
  }
  {
    std::lock_guard lock(info_mutex_);
    format_.fps = fps;
  }
  std::ostringstream msg;
  msg << "frame rate: requested " << config_.fps << " fps, driver gave " << fps << " fps";
  log(std::abs(fps - config_.fps) > 0.01 * config_.fps ? LogLevel::kWarning : LogLevel::kInfo,
      msg.str());
}

void V4l2Camera::apply_controls() {
  std::vector<AppliedControl> applied;
  // Auto modes first: a manual exposure time only takes once auto exposure is off.
  std::vector<std::pair<std::string, std::string>> order(config_.controls.begin(),
                                                         config_.controls.end());
  std::stable_partition(order.begin(), order.end(), [](const auto& kv) {
    const std::string n = normalize_name(kv.first);
    return n == "exposure" || n.find("auto") != std::string::npos;
  });

  for (const auto& [configured, value_text] : order) {
    const std::string key = normalize_name(configured);
    v4l2_queryctrl q{};
    bool found = false;
    for (const auto& a : kControlAliases) {
      if (key == a.name) {
        q.id = a.id;
        found = dev_->ioctl(VIDIOC_QUERYCTRL, &q) == 0;
        break;
      }
    }
    if (!found) {
      // Any other control the driver lists, by its normalized name.
      v4l2_queryctrl e{};
      e.id = V4L2_CTRL_FLAG_NEXT_CTRL;
      while (dev_->ioctl(VIDIOC_QUERYCTRL, &e) == 0) {
        if (normalize_name(reinterpret_cast<const char*>(e.name)) == key) {
          q = e;
          found = true;
          break;
        }
        e.id |= V4L2_CTRL_FLAG_NEXT_CTRL;
      }
    }
    if (!found || (q.flags & V4L2_CTRL_FLAG_DISABLED)) {
      log(LogLevel::kWarning,
          "control " + configured + ": the camera has no such control; ignored");
      continue;
    }

    std::optional<int64_t> value;
    const std::string v = normalize_name(value_text);
    if (key == "exposure_time_us") {
      // UVC exposure_absolute counts 100 µs units.
      if (const auto us = parse_number_rounded(value_text)) value = (*us + 50) / 100;
    } else if (q.id == V4L2_CID_EXPOSURE_AUTO && (v == "manual" || v == "auto")) {
      // UVC cameras offer manual (1) and aperture priority (3), their "auto" mode; other
      // drivers may only list full auto (0).
      value = V4L2_EXPOSURE_MANUAL;
      if (v == "auto") {
        v4l2_querymenu m{};
        m.id = q.id;
        m.index = V4L2_EXPOSURE_APERTURE_PRIORITY;
        value = dev_->ioctl(VIDIOC_QUERYMENU, &m) == 0 ? V4L2_EXPOSURE_APERTURE_PRIORITY
                                                       : V4L2_EXPOSURE_AUTO;
      }
    } else if (v == "true" || v == "on" || v == "yes") {
      value = 1;
    } else if (v == "false" || v == "off" || v == "no") {
      value = 0;
    } else {
      value = parse_integer(value_text);
    }
    if (!value && q.type == V4L2_CTRL_TYPE_MENU) {
      for (int64_t i = q.minimum; i <= q.maximum && !value; ++i) {
        v4l2_querymenu m{};
        m.id = q.id;
        m.index = static_cast<uint32_t>(i);
        if (dev_->ioctl(VIDIOC_QUERYMENU, &m) == 0 &&
            normalize_name(reinterpret_cast<const char*>(m.name)) == v) {
          value = i;
        }
      }
    }
    if (!value) {
      log(LogLevel::kWarning,
          "control " + configured + ": cannot use value '" + value_text + "'; ignored");
      continue;
    }
    int64_t want = *value;
    if (want < q.minimum || want > q.maximum) {
      const int64_t clamped = std::clamp<int64_t>(want, q.minimum, q.maximum);
      log(LogLevel::kWarning, "control " + configured + ": " + std::to_string(want) +
                                  " is outside [" + std::to_string(q.minimum) + ", " +
                                  std::to_string(q.maximum) + "]; using " +
                                  std::to_string(clamped));
      want = clamped;
    }
    v4l2_control c{};
    c.id = q.id;
    c.value = static_cast<int32_t>(want);
    if (const int r = dev_->ioctl(VIDIOC_S_CTRL, &c); r < 0) {
      log(LogLevel::kWarning, "control " + configured + ": setting " + std::to_string(want) +
                                  " failed: " + errno_text(r));
      continue;
    }
    v4l2_control back{};
    back.id = q.id;
    const bool read = dev_->ioctl(VIDIOC_G_CTRL, &back) == 0;
    const int64_t got = read ? back.value : want;
    applied.push_back({configured, q.id, want, got});
    log(got == want ? LogLevel::kInfo : LogLevel::kWarning,
        "control " + configured + ": requested " + std::to_string(want) + ", applied " +
            (read ? std::to_string(got) : std::string("(cannot be read back)")));
  }
  std::lock_guard lock(info_mutex_);
  controls_ = std::move(applied);
}

bool V4l2Camera::start_streaming() {
  v4l2_requestbuffers req{};
  req.count = static_cast<uint32_t>(config_.buffer_count);
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  if (const int r = dev_->ioctl(VIDIOC_REQBUFS, &req); r < 0) {
    stop("VIDIOC_REQBUFS failed: " + errno_text(r), true);
    return false;
  }
  if (req.count < 2) {
    stop("driver granted " + std::to_string(req.count) + " buffers; at least 2 are needed", true);
    return false;
  }
  buffers_.assign(req.count, {});
  for (uint32_t i = 0; i < req.count; ++i) {
    v4l2_buffer b{};
    b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    b.memory = V4L2_MEMORY_MMAP;
    b.index = i;
    if (const int r = dev_->ioctl(VIDIOC_QUERYBUF, &b); r < 0) {
      stop("VIDIOC_QUERYBUF failed: " + errno_text(r), true);
      return false;
    }
    void* p = dev_->mmap(b.length, b.m.offset);
    if (!p) {
      stop("mmap of buffer " + std::to_string(i) + " failed", true);
      return false;
    }
    buffers_[i] = {p, b.length};
    if (const int r = dev_->ioctl(VIDIOC_QBUF, &b); r < 0) {
      stop("VIDIOC_QBUF failed: " + errno_text(r), true);
      return false;
    }
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (const int r = dev_->ioctl(VIDIOC_STREAMON, &type); r < 0) {
    stop("VIDIOC_STREAMON failed: " + errno_text(r) +
             (r == -ENOSPC ? " (not enough USB bandwidth: use MJPEG, a lower rate or another hub)"
                           : ""),
         true);
    return false;
  }
  log(LogLevel::kInfo, "streaming with " + std::to_string(req.count) + " buffers");
  return true;
}

void V4l2Camera::stop(const std::string& reason, bool failure) {
  log(failure ? LogLevel::kError : LogLevel::kInfo, reason);
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  dev_->ioctl(VIDIOC_STREAMOFF, &type);  // fails harmlessly when unplugged or never started
  for (const auto& b : buffers_) {
    if (b.data) dev_->munmap(b.data, b.length);
  }
  if (!buffers_.empty()) {
    v4l2_requestbuffers req{};
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    dev_->ioctl(VIDIOC_REQBUFS, &req);  // count 0 frees the driver's buffers
  }
  buffers_.clear();
  dev_->close();
  open_ = false;
  have_frame_in_stream_ = false;
  if (failure) mark_down();
}

void V4l2Camera::mark_down() {
  state_ = SourceState::kDown;
  retry_at_ns_ = dev_->now_ns() + backoff_ns_;
  backoff_ns_ = std::min(2 * backoff_ns_, seconds_to_ns(config_.reconnect_max_s));
}

}  // namespace stereoflow
