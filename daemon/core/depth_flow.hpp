// 3D Depth Flow (depth-flow paper §2): per pixel the disparity d(P_t) and the motion vector
// mv = (dx, dy, d(P_t) - d(P_{t-1})), plus metric 3D position and velocity.
#pragma once

#include <opencv2/core.hpp>

namespace stereoflow {

/// Rectified stereo geometry used to triangulate: [X Y Z W]^T = Q [u v d 1]^T, in the
/// rectified-left camera frame (x right, y down, z forward, metres).
struct DisparityGeometry {
  cv::Matx44d Q = cv::Matx44d::eye();

  /// Ideal rectified pair: focal length f (px), principal point (cx, cy), baseline (m).
  static DisparityGeometry pinhole(double f_px, double cx_px, double cy_px, double baseline_m);
  /// 3D point of pixel (u, v) with disparity d (> 0).
  cv::Vec3f triangulate(float u, float v, float d) const {
    const double w = Q(3, 2) * d + Q(3, 3);
    const double inv = 1.0 / w;
    return {static_cast<float>((u * Q(0, 0) + Q(0, 3)) * inv),
            static_cast<float>((v * Q(1, 1) + Q(1, 3)) * inv), static_cast<float>(Q(2, 3) * inv)};
  }
  /// Focal length (px) and baseline (m) recovered from Q.
  double focal_px() const { return Q(2, 3); }
  double baseline_m() const { return 1.0 / std::abs(Q(3, 2)); }
  /// Projects a camera-frame point to pixel coordinates and disparity; false when z <= 0.
  bool project(const cv::Vec3f& p, float& u, float& v, float& d) const;
};

/// The per-pixel result of DepthFlow. All Mats have the image size and are reused.
struct DepthFlowField {
  cv::Mat motion_px;        ///< CV_32FC3 (dx, dy, dd): the paper's mv(P_t), px
  cv::Mat position_m;       ///< CV_32FC3 P_t in the rectified-left frame at t
  cv::Mat prev_position_m;  ///< CV_32FC3 P_{t-1} in the rectified-left frame at t-1
  cv::Mat velocity_mps;     ///< CV_32FC3 (P_t - P_{t-1}) / dt; includes the rig's own motion
  cv::Mat valid;            ///< CV_8UC1 255 where all of the above are trustworthy
  /// CV_8UC1 consistency margin of valid pixels, 0..255 (0 where invalid): the smaller of the
  /// left-right margin at t and the forward-backward margin (255 when not given).
  cv::Mat margin;
  double dt_s = 0.0;  ///< capture-time difference used
  int n_valid = 0;
};

/// Combines the disparity maps at t and t-1 with the backward flow (paper §2.2).
///
/// d(P_{t-1}) is read at p + flow(p) without blurring across depth edges: nearest neighbour,
/// or (default) bilinear only when the four neighbours are valid and within
/// `edge_max_spread_px` of each other, nearest otherwise. Both endpoints are triangulated and
/// subtracted (ΔZ is not linear in Δd). A pixel is valid when the disparity at t is valid
/// (left-right checked upstream), the flow is valid (forward-backward checked upstream), the
/// disparity at t-1 is valid at the match (left-right check at t-1), and the implied speed is
/// plausible: the paper's consistency checking extended to space and time.
class DepthFlow {
 public:
  enum class Sampling { kNearest, kEdgeAware };

  struct Params {
    Sampling sampling = Sampling::kEdgeAware;
    /// Largest spread of the four neighbours' disparities (px) that is still interpolated.
    float edge_max_spread_px = 1.0f;
    /// Ignore points beyond this depth (small disparities triangulate badly), metres.
    float max_depth_m = 15.0f;
    /// Reject pixels whose disparity changed by more than this between frames, px.
    float max_disparity_change_px = 8.0f;
    /// Reject pixels whose measured 3D speed (camera frame, includes ego-motion) is larger, m/s.
    float max_speed_mps = 8.0f;
  };

  explicit DepthFlow(const DisparityGeometry& geometry);
  DepthFlow(const DisparityGeometry& geometry, const Params& params);

  /// disparity_t, disparity_prev: CV_32F (invalid marked, see disparity.hpp); flow_bw:
  /// CV_32FC2 backward flow t -> t-1 on the left image; flow_valid: CV_8UC1 (empty = all
  /// valid); dt_s: capture time t minus t-1, > 0; disparity_margin, flow_margin: CV_8UC1
  /// left-right and forward-backward margins (Disparity::left_right_margin,
  /// DenseOpticalFlow::check_margin; empty = 255). Throws InputError on bad input.
  void process(const cv::Mat& disparity_t, const cv::Mat& disparity_prev, const cv::Mat& flow_bw,
               const cv::Mat& flow_valid, double dt_s, DepthFlowField& out,
               const cv::Mat& disparity_margin = cv::Mat(),
               const cv::Mat& flow_margin = cv::Mat()) const;

  const DisparityGeometry& geometry() const { return geometry_; }
  const Params& params() const { return params_; }

 private:
  bool sample_prev(const cv::Mat& disparity_prev, float x, float y, float& d) const;

  DisparityGeometry geometry_;
  Params params_;
};

}  // namespace stereoflow
