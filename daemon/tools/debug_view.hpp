// The offline runner's debugging picture of one stereo update: what each camera's flow
// detector saw and what flow stereo matched (stereoflow-run --debug-images).
#pragma once

#include <filesystem>

#include <opencv2/core.hpp>

#include "daemon/core/pouring_pipeline.hpp"

namespace stereoflow {

/// Renders a 2x2 mosaic, left camera on the left:
///   top:    rectified frames (the cameras' most recent, which may be one frame newer than the
///           pair) with the image-plane ROI outlined in yellow;
///   bottom: the flow image I_ff (gray) with this frame's own motion mask (`recent`) in red,
///           its vacated motion in blue, the matched points in green (left: (u, v); right:
///           (u − d, v)) and the change cue's rigidly moving (suppressed) blocks outlined in
///           magenta (the detector's latest frame, like the top row).
/// Reuses `canvas` between calls.
void render_debug_view(const PouringPipeline& pipeline, const PouringResult& result,
                       cv::Mat& canvas);

/// render_debug_view + PNG write; throws InputError when the file cannot be written.
void write_debug_view(const std::filesystem::path& file, const PouringPipeline& pipeline,
                      const PouringResult& result, cv::Mat& canvas);

}  // namespace stereoflow
