// Line plots rendered with OpenCV drawing only (library `stereoflow_plot`): the paper's Fig. 4
// view, "average flow position per time, relative to the centre of the receiver opening", with
// gaps where no flow was observed. Used by `stereoflowctl plot` and by offline tools that write
// a trajectory plot from results.csv.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow::plot {

/// One curve. A non-finite y (NaN) breaks the line: the paper draws no line where the flow
/// was not observed. Isolated finite samples are drawn as dots so they stay visible.
struct Series {
  std::string label;
  cv::Scalar color{0, 0, 0};  ///< BGR
  std::vector<double> x;
  std::vector<double> y;  ///< same length as x
};

/// Appearance and ranges of a plot. Ranges left unset fit the data (with a margin).
struct PlotOptions {
  cv::Size size{960, 540};  ///< output image size, pixels
  std::string title;
  std::string x_label = "time [s]";
  std::string y_label = "position [m]";
  std::optional<std::pair<double, double>> x_range;
  std::optional<std::pair<double, double>> y_range;
  /// Dashed horizontal reference lines, e.g. the receiver's rim at +-r.
  std::vector<double> y_reference_lines;
  int line_thickness_px = 2;
};

/// Where data coordinates land in a rendered plot, so callers and tests can locate things.
struct PlotFrame {
  cv::Rect area;  ///< the data area inside the axes, pixels
  double x_min = 0, x_max = 1, y_min = 0, y_max = 1;
  /// Pixel position of data point (x, y); y grows upwards in data, downwards in the image.
  cv::Point2d to_pixel(double x, double y) const;
};

/// Tick positions for [lo, hi]: steps of 1, 2 or 5 times a power of ten, about `target` ticks.
std::vector<double> nice_ticks(double lo, double hi, int target = 6);

/// Renders series into `out` (CV_8UC3, options.size, white background): axes, ticks with
/// labels, axis labels, title, legend and the curves. Returns the data-to-pixel mapping.
PlotFrame render_line_plot(const std::vector<Series>& series, const PlotOptions& options,
                           cv::Mat& out);

/// One row of a trajectory: time, whether flow was observed, average flow position (world, m).
struct TrajectorySample {
  double t_s = 0;
  bool flow = false;
  cv::Vec3d avg{0, 0, 0};
};

/// The paper's Fig. 4: average flow x and y (optionally z) relative to `target` over time.
struct TrajectoryPlotOptions {
  PlotOptions plot;
  cv::Vec3d target{0, 0, 0};  ///< e.g. the centre of the receiver opening, world frame, m
  bool include_z = false;
  /// Time axis starts at the first sample (t - t0) rather than at absolute t_s.
  bool relative_time = true;
  /// Radius of the receiver opening; when > 0, dashed lines at +-radius_m.
  double radius_m = 0;
};

/// Renders a trajectory plot (x blue-ish, y red-ish, z green). Samples with flow = false are
/// gaps. Returns the mapping of the data area.
PlotFrame render_trajectory_plot(const std::vector<TrajectorySample>& samples,
                                 const TrajectoryPlotOptions& options, cv::Mat& out);

/// Colours the trajectory plot uses, exposed for tests and legends elsewhere.
cv::Scalar trajectory_color_x();
cv::Scalar trajectory_color_y();
cv::Scalar trajectory_color_z();

/// Writes `image` as PNG; throws std::runtime_error naming the path when it cannot.
void write_png(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace stereoflow::plot
