// The paper's Fig. 4 view: average flow x and y over time, relative to the receiver's centre,
// with gaps where no flow was seen; optional ground truth drawn underneath.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// One sample of a time series; `valid` false draws a gap.
struct TrajectorySample {
  double t_s = 0;
  cv::Vec3d p{0, 0, 0};
  bool valid = false;
};

struct TrajectoryPlotOptions {
  std::string title = "average flow position";
  cv::Vec3d reference{0, 0, 0};  ///< subtracted from every position (receiver centre)
  cv::Size size{1000, 640};
  /// Half range of the y axis in metres; <= 0: from the data.
  double range_m = 0;
};

/// Renders the plot: top panel x(t), bottom panel y(t), in millimetres relative to the
/// reference. `truth` may be empty.
cv::Mat render_trajectory_plot(const std::vector<TrajectorySample>& measured,
                               const std::vector<TrajectorySample>& truth,
                               const TrajectoryPlotOptions& options);

}  // namespace stereoflow
