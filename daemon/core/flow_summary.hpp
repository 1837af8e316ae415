// Per-stereo-update description of the flow (paper IV "average flow position" plus the
// properties a flow-dynamics learner needs: amount, width, direction, image extent).
#pragma once

#include <cstdint>
#include <limits>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/core/stereo_match.hpp"

namespace stereoflow {

/// Summary of one stereo update. World frame, metres.
struct FlowSummary {
  bool flow = false;  ///< n_points_avg >= the minimum: points outside the height band are not flow
  int n_points = 0;   ///< flow points after the ROI
  int n_points_avg = 0;    ///< points used for the average (z below z_max)
  cv::Vec3d avg{0, 0, 0};  ///< mean of the points below z_max (valid when n_points_avg > 0)
  cv::Matx33d covariance = cv::Matx33d::zeros();  ///< of the points used for the average
  cv::Vec3d principal_axis{0, 0,
                           0};  ///< unit eigenvector of the largest eigenvalue (flow direction)
  double width_m =
      0;  ///< 2 * sqrt(second-largest eigenvalue): 1-sigma full width across the stream
  double length_m = 0;          ///< max - min of the points projected on the principal axis
  cv::Rect image_extent_left;   ///< bounding box of the matches in the rectified left image
  cv::Rect image_extent_right;  ///< same in the rectified right image
};

/// Computes the FlowSummary of one stereo update from the world points that survived the ROI.
class FlowSummarizer {
 public:
  struct Params {
    /// Flow is reported when at least this many points remain (the paper gives no number; a
    /// few stray matches of noise must not count as flow).
    int min_points = 10;
    /// Height band (world z, m) of the points that enter the average, covariance, axis, width
    /// and length. Paper IV: the mean of the points whose z is not above a height threshold
    /// (higher points are the source container or the operator).
    double z_min_m = -std::numeric_limits<double>::infinity();
    double z_max_m = std::numeric_limits<double>::infinity();
  };

  FlowSummarizer();
  explicit FlowSummarizer(const Params& p);

  /// points: world frame, after the ROI. matches: the flow-stereo matches of this update; the
  /// image extents come from them (they need not correspond one to one with `points`).
  /// `out` is overwritten. The principal axis points downwards (z <= 0) when it has a vertical
  /// component, otherwise its largest component is positive. Allocates nothing.
  void process(const std::vector<cv::Point3f>& points, const StereoMatches& matches,
               const Rectifier& rect, FlowSummary& out) const;

  const Params& params() const { return params_; }
  void set_params(const Params& p) { params_ = p; }

 private:
  Params params_;
};

}  // namespace stereoflow
