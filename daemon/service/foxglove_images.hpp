// The camera channels of the Foxglove server (docs/protocol.md, "Foxglove WebSocket"): the
// rectified frames as JPEG (foxglove.CompressedImage, the flow mask overlaid on request),
// their calibration (foxglove.CameraCalibration) and the camera frames (foxglove.FrameTransform),
// at foxglove.image_rate_hz. The pipeline offers each pair; a pair is copied into reused buffers
// only when one is due and the encoder thread is idle (otherwise it is skipped, counted), so the
// pipeline never waits and allocates nothing once the buffers have their size.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/service/daemon_config.hpp"

namespace stereoflow {

class FoxgloveImages {
 public:
  /// Frame ids: "camera_left", "camera_right" (the cameras, as in the MCAP export) and
  /// "rectified_left", "rectified_right" (the rectified cameras the images belong to).
  struct Encoded {
    int64_t t_ns[2] = {0, 0};    ///< capture times of the left and right frame
    std::string image[2];        ///< serialized foxglove.CompressedImage
    std::string calibration[2];  ///< serialized foxglove.CameraCalibration
    std::string transforms[4];   ///< serialized foxglove.FrameTransform, parent first
  };

  FoxgloveImages(const FoxgloveConfig& config, std::shared_ptr<const Rectifier> rect);
  ~FoxgloveImages();  // stops the encoder
  FoxgloveImages(const FoxgloveImages&) = delete;
  FoxgloveImages& operator=(const FoxgloveImages&) = delete;

  /// Any thread: whether a client wants the images (offer() does nothing without).
  void set_wanted(bool wanted) { wanted_.store(wanted, std::memory_order_relaxed); }
  /// Pipeline side: the rectified gray frames (CV_8UC1), their flow masks (CV_8UC1, may be
  /// empty) and capture times, and T_world_camera. Returns whether the pair was taken.
  bool offer(const cv::Mat& left, const cv::Mat& right, const cv::Mat& flow_left,
             const cv::Mat& flow_right, int64_t t_left_ns, int64_t t_right_ns,
             const cv::Matx44d& T_world_camera);
  /// Server side: swaps the newest encoded pair into `out` when there is one not taken yet.
  bool take(Encoded& out);

  uint64_t encoded() const { return encoded_.load(); }
  uint64_t skipped_busy() const {
    return busy_.load();
  }  ///< due pairs skipped: the encoder was busy

 private:
  void run();
  void encode(int side);

  FoxgloveConfig config_;
  std::shared_ptr<const Rectifier> rect_;
  const int64_t period_ns_;
  std::atomic<bool> wanted_{false};
  std::atomic<bool> busy_flag_{false};  // the encoder owns the input buffers
  int64_t next_due_ns_ = 0;             // pipeline side only
  std::atomic<uint64_t> encoded_{0}, busy_{0};

  // Input, written by offer() while !busy_flag_, read by the encoder while busy_flag_.
  cv::Mat gray_[2], flow_[2];
  int64_t t_ns_[2] = {0, 0};
  cv::Matx44d T_world_camera_ = cv::Matx44d::eye();

  // Encoder thread.
  std::mutex mu_;
  std::condition_variable cv_;
  bool stopping_ = false;
  bool pending_ = false;
  void* tj_ = nullptr;  // tjhandle
  cv::Mat rgb_;
  unsigned char* jpeg_ = nullptr;
  unsigned long jpeg_capacity_ = 0;
  Encoded work_;
  // Hand-over to the server thread.
  std::mutex out_mu_;
  Encoded ready_;
  bool ready_new_ = false;
  std::thread thread_;
};

}  // namespace stereoflow
