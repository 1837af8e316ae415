// What one camera's flow detector hands to the stereo stage.
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

namespace stereoflow {

/// The flow detection result of one rectified frame of one camera.
/// `flow` is the paper's I_ff (step E) in [0, 1] stored as CV_8UC1 scaled by 255, so the
/// paper's thresholds become `> 0` and `> 0.08 * 255`. `recent` is the motion mask of this frame
/// alone (before the temporal OR; 0 or 255, or kVacatedMotion where the pixel changed but shows
/// the background now), which the stereo stage may use to take point
/// positions without the temporal smear. `gray` is the rectified frame itself, which the stereo
/// stage may use to refine disparities on the stream's outline. Buffers are owned by the
/// detector (the camera stage) and reused.
/// Value of FlowImage::recent at this frame's motion pixels that show the background now (the
/// still-stream hold's test, StreamHold::mark_vacated): they changed, but what changed there has
/// left. They count as motion for detection; the stereo stage takes no position there.
constexpr uint8_t kVacatedMotion = 1;

struct FlowImage {
  cv::Mat flow;    ///< CV_8UC1, rectified, I_ff * 255
  cv::Mat recent;  ///< CV_8UC1, rectified, motion of this frame only: 0, 255, or kVacatedMotion
                   ///< (may be empty)
  cv::Mat gray;    ///< CV_8UC1, the rectified gray frame the above came from (may be empty)
  /// The right camera's stage only: its previous rectified gray frame, captured at prev_t_ns
  /// (empty, prev_t_ns = 0, at its first frame and for the left camera). The stereo stage
  /// measures the stream outline's image motion with it, to bring the right image to the left
  /// capture time (the cameras are not synchronized).
  cv::Mat prev_gray;
  int64_t prev_t_ns = 0;
  int64_t t_ns = 0;      ///< capture time of the frame (CLOCK_MONOTONIC ns)
  int64_t sequence = 0;  ///< frame index of this camera
};

}  // namespace stereoflow
