// The source container the robot holds (SetSourceContainer): its shape in its own frame, and
// the stage that removes its silhouette from the image-plane masks and its volume from the 3D
// points, except a short tube below the spout where the stream begins (docs/algorithms/roi.md).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/core/roi_mask.hpp"

namespace stereoflow {

/// The planner's model of the source container: its shape in the container frame (metres),
/// the spout, the stream's exit velocity and the margins.
struct SourceContainerModel {
  enum class Shape : uint8_t { kBox, kCylinder, kPrism };
  static constexpr double kDefaultMarginPx = 3.0;
  static constexpr double kDefaultMarginM = 0.005;
  static constexpr double kDefaultKeepRadiusM = 0.01;
  static constexpr double kDefaultKeepLengthM = 0.03;
  static constexpr double kMaxExitSpeedMps = 10.0;
  static constexpr size_t kMaxPolygon = 64;  ///< prism vertices

  Shape shape = Shape::kBox;
  cv::Vec3d box_min{0, 0, 0}, box_max{0, 0, 0};  ///< kBox: axis-aligned in the container frame
  double radius_m = 0;                           ///< kCylinder: about the container's z axis
  double z_min_m = 0, z_max_m = 0;               ///< kCylinder, kPrism: extent along z
  std::vector<cv::Vec2d> polygon;                ///< kPrism: convex x,y outline (either turn)
  cv::Vec3d spout{0, 0, 0};                      ///< where the stream leaves the container
  cv::Vec3d exit_velocity{0, 0, 0};              ///< the stream's velocity at the spout, m/s
  double margin_px = kDefaultMarginPx;           ///< silhouette growth in the images, px
  double margin_m = kDefaultMarginM;             ///< volume growth, m (images and points)
  /// The keep tube, never removed: the points within keep_radius_m of the stream's predicted
  /// start (the ballistic arc from the spout at exit_velocity, world gravity along -z), over
  /// keep_length_m of arc, with flat ends (nothing behind the spout is kept).
  double keep_radius_m = kDefaultKeepRadiusM;
  double keep_length_m = kDefaultKeepLengthM;
};

/// "" when the container is usable, otherwise a message naming the first bad field, e.g.
/// "box: min must be < max (z)": finite numbers, positive sizes, 3..kMaxPolygon vertices of a
/// strictly convex polygon, margins >= 0, keep radius and length > 0, exit speed <= 10 m/s
/// (all at most 10 m / 1000 px).
std::string source_container_validate(const SourceContainerModel& c);

/// Removes the container from what the stereo stage sees. The shape is a convex prism (a box,
/// a cylinder as its circumscribed 32-gon in the images, or the polygon), grown by margin_m
/// along every face normal. Images: the convex hull of the grown prism's projection (clipped at
/// a near plane), grown by margin_px, is cleared in both rectified masks, except the hull of
/// the keep tube's projection. Points: those inside the grown volume (the cylinder exactly) and
/// outside the keep tube are dropped. The world's z is up. Allocates nothing per frame (set()
/// allocates).
class SourceContainerExclusion {
 public:
  explicit SourceContainerExclusion(const Rectifier& rect);

  /// A container to remove (validated by the caller); clear() removes none.
  void set(const SourceContainerModel& c);
  void clear() { active_ = false; }
  bool active() const { return active_; }
  const SourceContainerModel& container() const { return c_; }

  /// Clears the silhouette in mask_left / mask_right (CV_8UC1, the rectified size) for the left
  /// camera at T_world_camera and the container at T_world_container. Not reentrant.
  void cut_masks(const cv::Matx44d& T_world_camera, const cv::Matx44d& T_world_container,
                 cv::Mat& mask_left, cv::Mat& mask_right);
  /// Removes, in place and keeping the order, the world points that excludes() names.
  void filter_points(const cv::Matx44d& T_world_container, std::vector<cv::Point3f>& pts) const;
  /// True when p_world lies in the grown volume and outside the keep tube.
  bool excludes(const cv::Matx44d& T_world_container, const cv::Vec3d& p_world) const;

  /// The keep tube's axis in the world at a container pose: kTubeNodes points from the spout
  /// along the predicted arc, equally spaced in arc length.
  static constexpr int kTubeNodes = 7;
  struct KeepTube {
    std::array<cv::Vec3d, kTubeNodes> node;
    std::array<cv::Vec3d, kTubeNodes> dir;  ///< unit tangent at each node
    double radius = 0;
    bool contains(const cv::Vec3d& p_world) const;
  };
  KeepTube keep_tube(const cv::Matx44d& T_world_container) const;

 private:
  static constexpr int kCylinderSides = 32;
  static constexpr int kMaxRing = static_cast<int>(SourceContainerModel::kMaxPolygon);
  // Projected vertices: both rings' corners and at most one near-plane crossing per edge.
  static constexpr int kMaxPixels = 5 * kMaxRing;
  static constexpr int kGrowDirs = 16;  // the pixel margin's disc as a circumscribed 16-gon
  bool inside_grown(const cv::Vec3d& p_container) const;
  void cut(const RectifiedView& view, const cv::Matx44d& T_camera_container, const KeepTube& tube,
           cv::Mat& mask);

  const Rectifier& rect_;
  bool active_ = false;
  SourceContainerModel c_;
  // The grown prism: ring_[0..ring_n_) in x,y (counter-clockwise), z in [z0_, z1_]; the
  // half-planes n.p <= d of its sides for the point test.
  std::array<cv::Vec2d, kMaxRing> ring_{};
  std::array<cv::Vec3d, kMaxRing> side_{};  // (nx, ny, d) of the grown sides
  int ring_n_ = 0;
  double z0_ = 0, z1_ = 0;
  std::vector<cv::Point2d> px_, hull_;            // sized once: kMaxPixels * kGrowDirs
  std::vector<cv::Point2d> keep_px_, keep_hull_;  // the tube's circles: kTubeNodes * kGrowDirs
  ConvexRowFill fill_, keep_fill_;
};

}  // namespace stereoflow
