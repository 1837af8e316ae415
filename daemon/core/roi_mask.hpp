// Image-plane ROI (paper II.D (1)): the ROI volumes projected into the rectified images.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/core/roi.hpp"

namespace stereoflow {

/// One rectified camera of the rig at a pose: world -> that camera's rectified frame, and its
/// pinhole intrinsics (from P1 or P2). The one place the masks' projection is defined.
struct RectifiedView {
  cv::Matx33d A;
  cv::Vec3d a;
  double fx = 0, fy = 0, cx = 0, cy = 0;

  /// camera 0: rectified left, 1: rectified right; T_camera_world = T_world_camera^-1 (of the
  /// left camera).
  static RectifiedView of(const Rectifier& rect, int camera, const cv::Matx44d& T_camera_world);
  cv::Vec3d to_camera(const cv::Vec3d& X_world) const { return A * X_world + a; }
  /// Pixel of a point in this camera's frame (z > 0).
  cv::Point2d pixel(const cv::Vec3d& X_camera) const {
    const double iz = 1.0 / X_camera[2];
    return {fx * X_camera[0] * iz + cx, fy * X_camera[1] * iz + cy};
  }
};

/// Fills convex image polygons into a mask row by row (pixel centres at integers): row r covers
/// y in [r - 0.5, r + 0.5] and within it the polygon's horizontal extent over the whole strip,
/// so adjacent polygons never leave a gap and a fill errs on the side of inside by at most one
/// pixel. Per-row buffers are made once: no allocation per polygon.
class ConvexRowFill {
 public:
  explicit ConvexRowFill(cv::Size size);
  /// Computes the rows first_row()..last_row() the polygon touches and each one's column span
  /// (inclusive, clamped to the image; empty when lo(r) > hi(r)). False when no row is touched.
  bool spans(const cv::Point2d* p, int n);
  int first_row() const { return r0_; }
  int last_row() const { return r1_; }
  int lo(int r) const { return lo_[r]; }
  int hi(int r) const { return hi_[r]; }
  /// Sets the polygon's pixels to `value`.
  void fill(cv::Mat& mask, const cv::Point2d* p, int n, uint8_t value);

 private:
  cv::Size size_;
  int r0_ = 0, r1_ = -1;
  std::vector<double> x_lo_, x_hi_;
  std::vector<int> lo_, hi_;
};

/// Renders the ROI as filled masks of both rectified images, so that flow stereo only runs
/// where a ray can meet the ROI volume. Each volume is a closed convex mesh (a cone as a
/// pyramid circumscribing it, a box as six quads); its back-facing faces are clipped at a near
/// plane and at the image borders in the camera frame, then projected and filled. Every ray
/// through the volume leaves it through a back face lying in front of the camera, so this covers
/// volumes that contain the camera or extend behind it. Allocates nothing after the masks exist.
class RoiMaskRenderer {
 public:
  struct Params {
    /// Sides of the pyramid that stands in for a cone (clamped to [8, 64]); the pyramid
    /// circumscribes the cone so the mask never cuts into it.
    int cone_segments = 32;
    /// Near clipping plane (m) in front of each rectified camera.
    double near_m = 1e-3;
    /// Faces are clipped this many pixels outside the image borders, so that polygon edges
    /// created by the clipping never fall inside the image and coordinates stay bounded.
    int margin_px = 4;
  };

  explicit RoiMaskRenderer(const Rectifier& rect);
  RoiMaskRenderer(const Rectifier& rect, const Params& p);

  /// Fills mask_left / mask_right (CV_8UC1, the rectified size, 255 inside, 0 outside) for `roi`
  /// with the camera at T_world_camera (X_world = T_world_camera * X_left). Union of the cones
  /// and boxes that act on the image (apply kBoth or kImage) minus the exclusions that do (those
  /// in the container frame placed by roi.T_world_container); no
  /// such cone or box means everything minus those exclusions (so an ROI of point-only volumes
  /// gives all-255 masks). Throws InputError for a singular T_world_camera.
  /// Not reentrant (it reuses a row workspace): one renderer per thread.
  void render(const Roi& roi, const cv::Matx44d& T_world_camera, cv::Mat& mask_left,
              cv::Mat& mask_right);

 private:
  struct View;
  void draw_cone(const RoiCone& c, const cv::Matx44d& T, const View& view, cv::Mat& mask,
                 uint8_t value);
  void draw_box(const RoiBox& b, const cv::Matx44d& T, const View& view, cv::Mat& mask,
                uint8_t value);
  void draw_face(const cv::Vec3d* verts, int n, const cv::Vec3d& interior, const View& view,
                 cv::Mat& mask, uint8_t value);

  const Rectifier& rect_;
  Params params_;
  ConvexRowFill fill_;
};

}  // namespace stereoflow
