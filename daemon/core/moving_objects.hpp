// Moving-object detection from Relative 3D Depth Flow (depth-flow paper §4.3): regions of
// large relative 3D motion, grouped in 3D on a downsampled grid and filtered by size.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/depth_flow.hpp"
#include "daemon/core/ego_motion.hpp"

namespace stereoflow {

/// One grid cell's robust summary (component-wise medians of its valid pixels).
struct FlowCell {
  int count = 0;                    ///< valid pixels in the cell (0 = empty)
  cv::Vec3f position_m{0, 0, 0};    ///< median 3D position, camera frame at t
  cv::Vec3f velocity_mps{0, 0, 0};  ///< median relative (world) velocity, camera frame at t
  float score = 0.f;                ///< noise-normalised motion (sigmas)
  /// Texture of the cell's image (smaller eigenvalue of the gradient structure tensor per
  /// pixel over the camera noise's gradient variance): measured only for cells that pass the
  /// motion gate, 0 otherwise.
  float texture_snr = 0.f;
  /// Mean consistency margin (0..1, DepthFlowField::margin) of the cell's sampled valid
  /// pixels: measured only for cells that pass the motion gate, 0 otherwise.
  float check_margin = 0.f;
  bool candidate = false;  ///< passes the motion gate (score and speed)
  bool moving = false;     ///< a candidate that also passes the texture and consistency gates
  bool grown = false;      ///< a candidate that joined an object without passing those gates
};

/// A moving region of one frame (before tracking), camera frame at t.
struct MovingObject {
  cv::Vec3f centroid_m{0, 0, 0};
  cv::Vec3f velocity_mps{0, 0, 0};
  cv::Vec3f min_m{0, 0, 0}, max_m{0, 0, 0};  ///< axis-aligned extent of its cells
  cv::Rect bbox_px;                          ///< image rectangle covered by its cells
  int points = 0;                            ///< valid pixels
  int cells = 0;
  float confidence = 0.f;  ///< 0..1 from the mean motion score
};

/// A moving region of the flow-only (one camera, still camera) mode.
struct ImageRegion {
  cv::Rect bbox_px;
  int cells = 0;
  float mean_flow_px = 0.f;
};

/// Grid-based detector: every `cell_px` square is summarised by medians; a cell moves when its
/// relative displacement exceeds `gate_sigmas` of the stereo noise model and `min_speed_mps`,
/// its image has the texture to be matched (`min_texture_snr`: where the image is flat, the
/// matched disparity and flow follow the noise and their motion is no evidence) and its pixels
/// pass the left-right and forward-backward checks with margin (`min_check_margin`); moving cells
/// are joined 8-connected when their depths are continuous; groups that are too small or larger
/// than a person are dropped. A group that passes then grows into the neighbouring candidates
/// that failed only the texture or consistency gate and move like it (`grow_velocity_ratio`):
/// they give its extent, box and centroid, never its velocity or its existence
/// (docs/algorithms/depth_flow.md). Buffers are sized on the first frame and reused.
class MovingObjects {
 public:
  struct Params {
    /// Grid cell side, px.
    int cell_px = 8;
    /// Pixel step inside a cell for the medians (2 = a quarter of the pixels, 4x faster).
    int sample_step_px = 2;
    /// Fewest valid pixels (fraction of the cell) for a cell to count.
    float min_cell_fill = 0.25f;
    /// Speed below which nothing is "moving" (walking people: 0.5-1.5 m/s), m/s.
    float min_speed_mps = 0.35f;
    /// Motion gate in sigmas of the cell's noise model.
    float gate_sigmas = 3.0f;
    /// Cell-median noise per endpoint: flow (px) and disparity (px).
    float flow_sigma_px = 0.15f;
    float disparity_sigma_px = 0.15f;
    /// Neighbouring cells join when their depths differ by less than max(gap, ratio * z).
    float depth_gap_m = 0.4f;
    float depth_gap_ratio = 0.1f;
    /// Size filter: fewest cells, fewest valid pixels, smallest largest side (m).
    int min_cells = 6;
    int min_points = 300;
    float min_extent_m = 0.2f;
    /// Largest side (m, across the view: x or y) of a person-sized blob: a larger moving region is
    /// a surface that only seems to move (shake on a weakly textured wall), not a walker.
    float max_extent_m = 3.0f;
    /// Low-texture gate: a candidate cell counts as moving only when the smaller eigenvalue of
    /// its image's gradient structure tensor (central differences, mean per pixel) is at least
    /// this many times the gradient variance the camera noise alone gives (image_noise_sigma^2
    /// / 2). 0 disables the gate.
    float min_texture_snr = 4.0f;
    /// Temporal noise of the camera image, gray levels (an upper bound is safe: the gate gets
    /// stricter).
    float image_noise_sigma = 2.0f;
    /// Consistency gate: a candidate cell counts as moving only when the mean left-right /
    /// forward-backward margin of its pixels (DepthFlowField::margin / 255) is at least this.
    /// 0 disables the gate.
    float min_check_margin = 0.7f;
    /// Growth of a detected group into the candidate cells around it that failed only the
    /// texture or consistency gate: a cell joins when its velocity differs from the group's by
    /// at most max(min_speed_mps, this x the group's speed) and its depth is continuous. 0: no
    /// growth.
    float grow_velocity_ratio = 0.5f;
    /// Flow-only mode: a cell moves when its median flow magnitude exceeds this (px/frame).
    float min_flow_px = 0.8f;
  };

  MovingObjects(const DisparityGeometry& geometry, const Params& params);

  /// Detects moving objects in `field` with its relative flow. `image` is the rectified left
  /// image at t (CV_8UC1) for the low-texture gate; empty: no gate. `objects` is cleared and
  /// refilled (capacity kept).
  void process(const DepthFlowField& field, const RelativeFlow& relative,
               std::vector<MovingObject>& objects, const cv::Mat& image = cv::Mat());

  /// Flow-only mode for a single still camera: regions of large 2D flow (flow CV_32FC2,
  /// valid CV_8UC1 or empty).
  void process_flow_only(const cv::Mat& flow, const cv::Mat& valid,
                         std::vector<ImageRegion>& regions);

  /// The grid of the last process() call (row-major, grid_size() cells).
  const std::vector<FlowCell>& cells() const { return cells_; }
  cv::Size grid_size() const { return grid_; }
  const Params& params() const { return params_; }

 private:
  void ensure_grid(cv::Size image);
  int label_components(bool use_depth);
  // Grows the accepted groups (owner_) into gated-out candidate cells that move with them.
  void grow_groups();
  // Per-cell medians and motion test for grid rows [gy0, gy1) with one stripe's scratch.
  void measure_cells(const DepthFlowField& field, const RelativeFlow& relative,
                     const cv::Mat& image, int gy0, int gy1, std::vector<float> (&scratch)[6]);
  // Texture SNR of the image in cell (gx, gy) (see Params::min_texture_snr).
  float texture_snr(const cv::Mat& image, int gx, int gy) const;

  DisparityGeometry geometry_;
  Params params_;
  cv::Size image_{0, 0}, grid_{0, 0};
  std::vector<FlowCell> cells_;
  struct Group {
    cv::Vec3f psum{0, 0, 0}, vsum{0, 0, 0};
    cv::Vec3f lo{1e9f, 1e9f, 1e9f}, hi{-1e9f, -1e9f, -1e9f};
    int gx0 = 1 << 30, gy0 = 1 << 30, gx1 = -1, gy1 = -1;
    float score_sum = 0.f;
    int points = 0, cells = 0;
  };
  // Adds cell c to g; `evidence`: its velocity and score count too.
  void add_cell(Group& g, int c, bool evidence) const;
  // The size filter (min_cells, min_points, min_extent_m, max_extent_m).
  bool passes(const Group& g) const;
  std::vector<int> labels_, stack_;
  std::vector<Group> acc_;
  // Per cell: the accepted group (index into acc_) it belongs to after growth, -1 none.
  std::vector<int> owner_;
  std::vector<Group> grown_;
  // Cells are measured in kStripes fixed bands of grid rows on OpenCV's pool, each band with
  // its own scratch (the result does not depend on the thread count).
  static constexpr int kStripes = 4;
  std::vector<float> scratch_[kStripes][6];
};

}  // namespace stereoflow
