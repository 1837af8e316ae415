// Per-stereo-update description of the flow (paper IV "average flow position" plus the
// properties a flow-dynamics learner needs: amount, width, direction, image extent).
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

namespace stereoflow {

/// Summary of one stereo update. World frame, metres.
struct FlowSummary {
  bool flow = false;        ///< point count >= the minimum
  int n_points = 0;         ///< flow points after the ROI
  int n_points_avg = 0;     ///< points used for the average (z below z_max)
  cv::Vec3d avg{0, 0, 0};   ///< mean of the points below z_max (valid when n_points_avg > 0)
  cv::Matx33d covariance = cv::Matx33d::zeros();  ///< of the points used for the average
  cv::Vec3d principal_axis{0, 0, 0};  ///< unit eigenvector of the largest eigenvalue (flow direction)
  double width_m = 0;       ///< 2 * sqrt(second-largest eigenvalue): 1-sigma full width across the stream
  double length_m = 0;      ///< max - min of the points projected on the principal axis
  cv::Rect image_extent_left;   ///< bounding box of the matches in the rectified left image
  cv::Rect image_extent_right;  ///< same in the rectified right image
};

}  // namespace stereoflow
