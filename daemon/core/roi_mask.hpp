// Image-plane ROI (paper II.D (1)): the ROI volumes projected into the rectified images.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"
#include "daemon/core/roi.hpp"

namespace stereoflow {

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
  /// and boxes that act on the image (apply kBoth or kImage) minus the exclusions that do; no
  /// such cone or box means everything minus those exclusions (so an ROI of point-only volumes
  /// gives all-255 masks). Throws InputError for a singular T_world_camera.
  /// Not reentrant (it reuses a row workspace): one renderer per thread.
  void render(const Roi& roi, const cv::Matx44d& T_world_camera, cv::Mat& mask_left,
              cv::Mat& mask_right);

 private:
  struct View;
  void draw_cone(const RoiCone& c, const View& view, cv::Mat& mask, uint8_t value);
  void draw_box(const RoiBox& b, const View& view, cv::Mat& mask, uint8_t value);
  void draw_face(const cv::Vec3d* verts, int n, const cv::Vec3d& interior, const View& view,
                 cv::Mat& mask, uint8_t value);
  void fill_convex(cv::Mat& mask, const cv::Point2d* p, int n, uint8_t value);

  const Rectifier& rect_;
  Params params_;
  std::vector<double> row_lo_, row_hi_;  // per-row extent of the polygon being filled
};

}  // namespace stereoflow
