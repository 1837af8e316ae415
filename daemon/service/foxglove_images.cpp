#include "daemon/service/foxglove_images.hpp"

#include <turbojpeg.h>

#include <stdexcept>

#include "daemon/capture/start_clock.hpp"
#include "daemon/io/foxglove_fields.hpp"
#include "foxglove/CameraCalibration.pb.h"
#include "foxglove/CompressedImage.pb.h"
#include "foxglove/FrameTransform.pb.h"

namespace stereoflow {
namespace {

constexpr const char* kCamera[2] = {"camera_left", "camera_right"};
constexpr const char* kRectified[2] = {"rectified_left", "rectified_right"};

cv::Matx44d rotation_only(const cv::Matx33d& R) {
  return {R(0, 0), R(0, 1), R(0, 2), 0, R(1, 0), R(1, 1), R(1, 2), 0,
          R(2, 0), R(2, 1), R(2, 2), 0, 0,       0,       0,       1};
}

}  // namespace

FoxgloveImages::FoxgloveImages(const FoxgloveConfig& config, std::shared_ptr<const Rectifier> rect)
    : config_(config),
      rect_(std::move(rect)),
      period_ns_(config.image_rate_hz > 0 ? static_cast<int64_t>(1e9 / config.image_rate_hz) : 0) {
  if (period_ns_ == 0) return;  // no images
  tj_ = tjInitCompress();
  if (!tj_) throw std::runtime_error("foxglove: cannot start the JPEG encoder");
  const cv::Size size = rect_->size();
  jpeg_capacity_ = tjBufSize(size.width, size.height, TJSAMP_420);
  jpeg_ = tjAlloc(static_cast<int>(jpeg_capacity_));
  thread_ = std::thread([this] { run(); });
}

FoxgloveImages::~FoxgloveImages() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  if (jpeg_) tjFree(jpeg_);
  if (tj_) tjDestroy(tj_);
}

bool FoxgloveImages::offer(const cv::Mat& left, const cv::Mat& right, const cv::Mat& flow_left,
                           const cv::Mat& flow_right, int64_t t_left_ns, int64_t t_right_ns,
                           const cv::Matx44d& T_world_camera) {
  if (period_ns_ == 0 || !wanted_.load(std::memory_order_relaxed) || left.empty() || right.empty())
    return false;
  // An eighth of a period early counts as due (cameras at about the image rate jitter), while
  // the due time advances by whole periods, so the average rate stays at most the configured.
  if (t_left_ns + period_ns_ / 8 < next_due_ns_) return false;
  if (busy_flag_.load(std::memory_order_acquire)) {
    busy_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  // The encoder is idle and does not touch the buffers until pending_ is set.
  left.copyTo(gray_[0]);
  right.copyTo(gray_[1]);
  const bool overlay = config_.image_overlay;
  if (overlay && !flow_left.empty())
    flow_left.copyTo(flow_[0]);
  else
    flow_[0].release();
  if (overlay && !flow_right.empty())
    flow_right.copyTo(flow_[1]);
  else
    flow_[1].release();
  t_ns_[0] = t_left_ns;
  t_ns_[1] = t_right_ns ? t_right_ns : t_left_ns;
  T_world_camera_ = T_world_camera;
  // The next pair due a period after the due time, or after this pair when it came a period late.
  next_due_ns_ =
      next_due_ns_ + period_ns_ > t_left_ns ? next_due_ns_ + period_ns_ : t_left_ns + period_ns_;
  busy_flag_.store(true, std::memory_order_release);
  {
    std::lock_guard<std::mutex> lock(mu_);
    pending_ = true;
  }
  cv_.notify_one();
  return true;
}

bool FoxgloveImages::take(Encoded& out) {
  std::lock_guard<std::mutex> lock(out_mu_);
  if (!ready_new_) return false;
  std::swap(out, ready_);
  ready_new_ = false;
  return true;
}

void FoxgloveImages::encode(int side) {
  const cv::Mat& g = gray_[side];
  const cv::Mat& f = flow_[side];
  const unsigned char* src = g.data;
  int pitch = static_cast<int>(g.step);
  int format = TJPF_GRAY, sampling = TJSAMP_GRAY;
  if (!f.empty() && f.size() == g.size()) {
    // The flow mask (I_ff) in red over the gray frame.
    rgb_.create(g.size(), CV_8UC3);
    for (int y = 0; y < g.rows; ++y) {
      const uint8_t* gp = g.ptr<uint8_t>(y);
      const uint8_t* fp = f.ptr<uint8_t>(y);
      uint8_t* o = rgb_.ptr<uint8_t>(y);
      for (int x = 0; x < g.cols; ++x, o += 3) {
        const int v = gp[x], m = fp[x];
        o[0] = static_cast<uint8_t>(v + ((255 - v) * m) / 255);
        o[1] = static_cast<uint8_t>(v - (v * m) / 510);
        o[2] = o[1];
      }
    }
    src = rgb_.data;
    pitch = static_cast<int>(rgb_.step);
    format = TJPF_RGB;
    sampling = TJSAMP_420;
  }
  unsigned long size = jpeg_capacity_;
  const int rc = tjCompress2(static_cast<tjhandle>(tj_), src, g.cols, pitch, g.rows, format, &jpeg_,
                             &size, sampling, config_.jpeg_quality, TJFLAG_NOREALLOC);
  foxglove::CompressedImage m;
  foxglove_set_time(m.mutable_timestamp(), t_ns_[side]);
  m.set_frame_id(kRectified[side]);
  m.set_format("jpeg");
  if (rc == 0) m.set_data(jpeg_, size);
  m.SerializeToString(&work_.image[side]);

  // The rectified camera: K from its projection, no distortion, P = [K | 0] in its own frame.
  const cv::Matx34d& P = side == 0 ? rect_->P1() : rect_->P2();
  foxglove::CameraCalibration c;
  foxglove_set_time(c.mutable_timestamp(), t_ns_[side]);
  c.set_frame_id(kRectified[side]);
  c.set_width(static_cast<uint32_t>(g.cols));
  c.set_height(static_cast<uint32_t>(g.rows));
  c.set_distortion_model("plumb_bob");
  for (int i = 0; i < 5; ++i) c.add_d(0.0);
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) c.add_k(P(r, k));
  for (int i = 0; i < 9; ++i) c.add_r(i % 4 == 0 ? 1.0 : 0.0);
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) c.add_p(P(r, k));
    c.add_p(0.0);
  }
  c.SerializeToString(&work_.calibration[side]);
  work_.t_ns[side] = t_ns_[side];
}

void FoxgloveImages::run() {
  const StereoCalibration& cal = rect_->calibration();
  foxglove::FrameTransform tf;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return pending_ || stopping_; });
      if (stopping_) return;
      pending_ = false;
    }
    encode(0);
    encode(1);
    const cv::Matx44d T[4] = {T_world_camera_, T_left_right(cal.R, cal.T),
                              rotation_only(rect_->R1().t()), rotation_only(rect_->R2().t())};
    const char* parent[4] = {"world", kCamera[0], kCamera[0], kCamera[1]};
    const char* child[4] = {kCamera[0], kCamera[1], kRectified[0], kRectified[1]};
    for (int i = 0; i < 4; ++i) {
      foxglove_set_transform(&tf, parent[i], child[i], T[i]);
      foxglove_set_time(tf.mutable_timestamp(), t_ns_[0]);
      tf.SerializeToString(&work_.transforms[i]);
    }
    busy_flag_.store(false, std::memory_order_release);  // the inputs are free again
    encoded_.fetch_add(1, std::memory_order_relaxed);
    std::lock_guard<std::mutex> lock(out_mu_);
    std::swap(work_, ready_);
    ready_new_ = true;
  }
}

}  // namespace stereoflow
