// The falling-texture test of the default flow detector: motion counts as flow only near places
// where the image's texture is seen falling fast along the projected gravity direction. See
// docs/algorithms/flow_detection.md ("Falling texture").
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// Gates one camera's per-frame motion mask by falling-texture evidence.
///
/// Each block_px block with motion keeps one tested pixel (its strongest change when it starts)
/// and a strip of strip_px samples through it along the local line direction (snapped into the
/// fan around the falling direction). Every frame, the strip of this frame is compared with the
/// previous frame's shifted back by each integer displacement δ of the fan (|δ| in [min_px,
/// max_px], within fan_deg of the falling direction) and by each small motion (|δ|∞ <= near_px);
/// the costs (sums of absolute differences, exposure gain applied) are running means over the
/// frames. The block falls when its pixel changed (change_sigma σ per sample) in steady_frames of
/// the last 4 frames and the best fan displacement's cost is at most `ratio` times the best small
/// motion's. Motion is kept only within reach_px of a block that fell in the last memory_frames
/// frames (counting only frames with at least min_blocks falling blocks); the rest is cleared.
/// Allocates nothing per frame after the first.
class FallingTexture {
 public:
  struct Params {
    bool enabled = false;       ///< off (the default): the mask is left as it is
    int min_px = 4;             ///< smallest displacement searched, px/frame
    int max_px = 32;            ///< largest displacement searched, px/frame
    float fan_deg = 35.0f;      ///< largest angle between a displacement and the falling direction
    int strip_px = 11;          ///< samples of the compared strip (odd)
    int near_px = 3;            ///< small motions: |δ|∞ <= this, px/frame (< min_px)
    float ratio = 0.35f;        ///< falling: best fan cost <= ratio * best small-motion cost
    float change_sigma = 1.0f;  ///< changed: best small-motion cost above this many σ per sample
    int steady_frames = 3;      ///< changed in at least this many of the last 4 frames
    int min_mask_px = 4;        ///< blocks with fewer motion pixels are not tested
    int block_px = 8;           ///< side of the blocks, px
    int reach_px = 24;      ///< motion is kept this far from a falling block (block-rounded), px
    int memory_frames = 3;  ///< a falling block keeps its reach for this many frames
    int min_blocks = 2;     ///< a frame with fewer falling blocks counts as none
  };
  struct Stats {
    int tested_blocks = 0;
    int falling_blocks = 0;
    int cleared_pixels = 0;  ///< motion pixels this frame's gate removed
  };

  static void validate(const Params& p);
  FallingTexture(cv::Size image_size, const Params& p);
  void set_params(const Params& p);
  /// The image direction of falling (need not be unit). Zero: straight down the image.
  void set_gravity_direction_px(cv::Vec2f down);
  /// prev16, curr16: the two frames, 3x3-binomial smoothed x16 (CV_16SC1, MotionCue::smoothed);
  /// gain: curr ≈ gain·prev; noise σ² = max(noise_a + noise_b·I, noise_floor²) in gray levels
  /// (MotionCue::Stats). Clears the pixels of `mask` (CV_8UC1) that no falling evidence reaches.
  void process(const cv::Mat& prev16, const cv::Mat& curr16, float gain, float noise_a,
               float noise_b, float noise_floor, cv::Mat& mask);
  void reset();
  const Stats& stats() const { return stats_; }

  template <typename Archive>
  void state_io(Archive& a) {
    a.io(age_);
    a.io(cand_);
    a.io(strip_);
    a.io(frames_);
    a.io(changed_);
    a.io(acc_);
  }

 private:
  static constexpr int kRing = 4;        // frames of change history per block
  static constexpr int kCostShift = 12;  // costs stored as SAD / 4 (x16 gray, x1024 gain)
  static constexpr int kCostMax = 65535;
  void build_fan();
  void start_block(size_t k, const cv::Mat& mask, int pixel);
  bool test_block(size_t k, const int16_t* b, const int16_t* a, int gq, int need);

  cv::Size size_;
  Params params_;
  cv::Vec2f down_{0, 1};
  std::vector<cv::Point> fan_;  // the fan's displacements
  size_t costs_ = 0;            // fan_.size() + small motions
  int bw_ = 0, bh_ = 0;
  std::vector<uint8_t> age_;      // per block: frames since it last fell (saturating)
  std::vector<int> cand_;         // ...its tested pixel (y * width + x), -1: none
  std::vector<int> strip_;        // ...strip_px sample offsets (dy * width + dx) of its strip
  std::vector<int> extent_;       // ...its strip's extent: x0, x1, y0, y1
  std::vector<uint8_t> frames_;   // ...frames its costs hold (0: start afresh)
  std::vector<uint8_t> changed_;  // ...bit j: its pixel changed j frames ago
  std::vector<uint16_t>
      acc_;  // ...running mean of each fan displacement's cost, then each small motion's
  std::vector<int> count_, best_r_, best_x_;
  std::vector<uint8_t> falling_, open_;
  Stats stats_;
};

}  // namespace stereoflow
