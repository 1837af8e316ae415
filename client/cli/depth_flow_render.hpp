// The depth-flow diagnostic view (stereoflowctl snapshot --view depth-flow): the rectified left
// image with the 3D Depth Flow's motion vectors drawn as arrows (colour = relative speed) and
// the tracked objects' boxes with their ids and speeds, plus a caption and the avoidance
// direction seen from above. OpenCV drawing only (library stereoflow_plot).
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow::plot {

/// One motion vector: the pixel at t and its image motion t-1 -> t, plus its relative speed.
struct MotionVector {
  cv::Point2f at;         ///< px, rectified left image at t
  cv::Point2f motion_px;  ///< px, t-1 -> t
  float speed_mps = 0;    ///< |relative 3D velocity|
};

/// One tracked object as drawn.
struct ObjectBox {
  int id = 0;
  cv::Rect bbox_px;
  float speed_mps = 0;
  float distance_m = 0;
  bool confirmed = true;  ///< false: a tentative track, drawn with a thin box and a "?"
};

struct DepthFlowScene {
  cv::Mat left;               ///< rectified left image, CV_8UC1 (may be empty)
  cv::Size image_size{0, 0};  ///< used when `left` is empty
  std::vector<MotionVector> vectors;
  std::vector<ObjectBox> objects;
  cv::Vec3f avoidance_direction{0, 0, 0};  ///< camera frame (x right, z forward); zero: none
  float vector_gain = 3.f;                 ///< arrows are drawn this many times their length
  float speed_full_scale_mps = 1.5f;       ///< speed at the red end of the colour scale
  std::string caption;
};

/// Renders `scene` into `out` (CV_8UC3): the left image scaled to at least 640 px wide.
/// Returns the scale applied to image coordinates.
double render_depth_flow_view(const DepthFlowScene& scene, cv::Mat& out);

}  // namespace stereoflow::plot
