// The paper's Fig. 3 diagnostic view rendered with OpenCV drawing only (library
// `stereoflow_plot`): left and right camera views, the flow images, the 3D flow points coloured
// by their x position, and the ROI outline, plus two orthographic 3D views (+y and +x
// directional), in a 3 x 2 grid of camera-sized tiles:
//
//   left camera | right camera | 3D view along +y (x right, z up)
//   flow left   | flow right   | 3D view along +x (-y right, z up)
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow::plot {

/// A 3D line segment (world frame, metres), e.g. one edge of an ROI outline.
struct Segment3d {
  cv::Point3d a, b;
};

/// What a snapshot shows. Images are rectified CV_8UC1; any of them may be empty.
struct SnapshotScene {
  cv::Mat left, right;            ///< rectified camera images
  cv::Mat flow_left, flow_right;  ///< rectified flow images, 0..255
  std::vector<cv::Point3f> points_world;
  cv::Matx34d p_left = cv::Matx34d::eye();  ///< rectified projections (of rectified-left coords)
  cv::Matx34d p_right = cv::Matx34d::eye();
  cv::Matx44d t_rectified_world = cv::Matx44d::eye();  ///< X_rectified_left = T * X_world
  std::vector<Segment3d> roi_edges;        ///< ROI volumes' outline, world frame (yellow)
  std::vector<Segment3d> exclusion_edges;  ///< ROI exclusions' outline (red)
  std::vector<Segment3d> opening_edges;    ///< fitted receiving opening's rim, world frame (green)
  bool flow = false;
  cv::Vec3d avg{0, 0, 0};  ///< average flow position, drawn when `flow`
  std::string caption;     ///< one line drawn on the first tile (sequence, counts)
};

/// Where each tile went in the output.
struct SnapshotLayout {
  cv::Size tile;
  cv::Rect left, right, view_y, flow_left, flow_right, view_x;
};

/// Renders `scene` into `out` (CV_8UC3, 3 tile widths x 2 tile heights; the tile is the left
/// image's size, 640x480 when there is none).
SnapshotLayout render_snapshot(const SnapshotScene& scene, cv::Mat& out);

/// Pixel of world point X in a rectified image (projection P of T * X); false when X is
/// behind the camera.
bool project_point(const cv::Matx34d& P, const cv::Matx44d& t_rectified_world, const cv::Point3d& X,
                   cv::Point2d& pixel);

/// Outline of a cone (apex, unit axis into the cone): the base circle and `n_generators`
/// lines from the apex to it.
std::vector<Segment3d> cone_outline(const cv::Vec3d& apex, const cv::Vec3d& axis,
                                    double half_angle_deg, double length_m, int n_generators = 8);
/// The 12 edges of an axis-aligned box.
std::vector<Segment3d> box_outline(const cv::Vec3d& min, const cv::Vec3d& max);

/// Colour of a point by its x position within [x_min, x_max] (jet colour map, BGR).
cv::Scalar color_for_x(double x, double x_min, double x_max);

}  // namespace stereoflow::plot
