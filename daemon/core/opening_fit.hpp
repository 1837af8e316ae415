// Container-opening detection from the stereo pair (paper 000 §III): the opening is a known 3D
// polyline; its pose is found by maximizing the agreement between the projected polyline and
// the image edges in both rectified images. See docs/algorithms/opening_fit.md.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/rectification.hpp"

namespace stereoflow {

/// The rim of an opening in the container's own frame (metres): an ordered, closed polyline
/// around the container's +z axis (the axis points out of the opening).
struct OpeningShape {
  std::vector<cv::Point3d> polyline_m;
  /// True when turning the shape about its z axis does not change it (a circle): the spin is
  /// then unobservable and the fit has 5 degrees of freedom (centre + axis) instead of 6.
  bool axisymmetric = false;
  /// Thickness of the rim's wall (m): the rim is two edges, the polyline (its outer border)
  /// and the polyline offset inwards by wall_m. 0: unknown, estimated within the bounds'
  /// wall range (or, with OpeningBounds::wall_max_m = 0, the rim is one edge).
  double wall_m = 0;

  /// A circle of `radius_m` in the container's z = 0 plane, centred on the origin.
  static OpeningShape circle(double radius_m, int n_points = 64);
  /// Centroid of the polyline vertices (the "opening centre" in the container frame).
  cv::Point3d centre() const;
};

/// Search box around the initial pose. Translation is per world axis; rotation bounds the
/// angle of the rotation applied to the initial orientation (about the opening centre).
struct OpeningBounds {
  double translation_m = 0.1;  ///< ± per axis, as the original implementation
  double rotation_rad = 0.2;   ///< ± rotation angle, as the original implementation
  /// ± relative size of the polyline (0 keeps it as given). A real rim has a thickness, so
  /// the strongest edge may be its inner or its outer border; letting the size adapt keeps the
  /// centre and the depth unbiased by that choice (opening_fit.md).
  double scale = 0.1;
  /// Range of the estimated wall thickness (m) when the shape's wall_m is 0; wall_max_m = 0
  /// models the rim as one edge.
  double wall_min_m = 0.0015;
  double wall_max_m = 0.008;
};

/// Result of a fit. World frame, metres.
struct OpeningFit {
  bool fitted = false;
  std::string reason;  ///< why fitted is false (empty when fitted)
  cv::Matx44d T_world_container = cv::Matx44d::eye();
  cv::Vec3d centre_m{0, 0, 0};  ///< opening centre (polyline centroid) in the world
  cv::Vec3d axis{0, 0, 1};      ///< unit container +z in the world (out of the opening)
  double scale = 1.0;           ///< fitted size of the polyline relative to the given one
  double wall_m = 0;            ///< wall thickness used (given or estimated; 0: one edge)
  /// Quality in [0, 1]: the mean over both images and all rim samples of the alignment of the
  /// rim with the image edges (0 for samples without an edge). Compare with min_quality.
  double quality = 0;
  double score_left = 0, score_right = 0;      ///< per-image objective terms
  double matched_left = 0, matched_right = 0;  ///< fraction of rim samples on an edge
  bool at_bound = false;                       ///< the optimum lies on the search bounds
  int evaluations = 0;
  /// Fraction of the rim's 3D points whose projections lie on an edge in both images.
  double stereo_support = 0;
  /// Score margin over the best competing pose, 1 - score(competitor) / score(best), the
  /// competitor being the best local optimum whose centre lies at least mode_separation_m
  /// away (or whose axis differs by mode_separation_deg); 1 when the restarts found none.
  /// Below Params::min_margin the fit is refused as "ambiguous".
  double margin = 1;
  cv::Vec3d competitor_centre_m{0, 0, 0};  ///< centre of that competitor (when margin < 1)
  int modes = 1;                           ///< distinct feasible optima the restarts found
  /// Over several image pairs (combine_opening_fits): pairs used, and the largest distance
  /// of a pair's centre (axis) from the reported one. One pair: 1, 0, 0.
  int pairs = 1;
  double spread_centre_m = 0, spread_axis_deg = 0;
  /// The rim's stereo depth at the reported pose: the rim points whose disparity was measured,
  /// and the standard error of their median depth from their scatter (m; 0: not measured).
  int depth_points = 0;
  double depth_error_m = 0;
};

/// Where a point (typically the average flow position) lies relative to a fitted opening.
struct OpeningRelative {
  cv::Vec3d offset_m{0, 0, 0};  ///< point - opening centre, world frame (paper Fig. 15, 18)
  cv::Vec2d in_plane_m{0, 0};   ///< offset in the opening plane, container x, y axes
  double height_m = 0;          ///< signed distance above the opening plane (along the axis)
  double radial_m = 0;          ///< |in_plane_m|
  bool inside = false;          ///< projection along the axis falls inside the rim polygon
};

/// Relates a world point to the opening: offset from the centre, and whether it lies above
/// (or below) the inside of the rim polygon (scaled by fit.scale).
OpeningRelative relate_to_opening(const OpeningShape& shape, const OpeningFit& fit,
                                  const cv::Vec3d& point_world_m);

/// Fits an opening shape to a pair of rectified gray images.
///
/// Usage: construct with the rectification geometry once; per image pair call set_images()
/// (edges are computed once into reused buffers), then fit() as often as needed.
class OpeningFitter {
 public:
  enum class Score {
    /// The original implementation's score: |Sobel| per axis blurred, alignment of the sign-folded
    /// rim normal
    /// with the folded gradient, mean over matched samples only, single scale.
    kOriginal,
    /// Structure tensor (blurred gx², gxgy, gy²): per sample the RMS gradient across the rim,
    /// sqrt(nᵀJn) / edge_threshold, on matched samples; mean over all samples (unmatched count
    /// 0, so coverage is rewarded); a coarse stage, then a fine stage on a narrow blur for
    /// sub-pixel precision.
    kTensor,
  };

  struct Params {
    Score score = Score::kTensor;
    /// Pre-blur (box, px) before Sobel, as the original.
    int box_blur_px = 3;
    /// Gaussian kernel (px, odd) of the coarse stage: 21 as the original; wide basin.
    int coarse_gauss_px = 21;
    /// Gaussian kernel (px, odd) and pre-blur (px) of the fine stage (kTensor only; kernel 0
    /// disables the stage). Narrow on purpose: a wide blur mixes the rim with the nearby
    /// silhouette and texture edges and biases the depth (measured in opening_fit.md). 9 since
    /// rectification keeps the raw focal length (213 instead of 159 px on the scene rig: the
    /// 7 px chosen then, scaled); with 7 the axis error rose from ~0.4° to 1.05–1.08°.
    int fine_gauss_px = 9;
    int fine_box_blur_px = 1;
    /// A rim sample "matches" when the edge strength there exceeds this (units of a 3x3 Sobel
    /// of the 8-bit image, as the original's 50).
    double edge_threshold = 50.0;
    /// An image is infeasible when fewer rim samples than this fraction match (original 0.4).
    double min_matched = 0.4;
    /// Spacing (px) of rim samples along the projected polyline; 0 samples the vertices only
    /// (the original).
    double sample_spacing_px = 2.0;
    /// A fit with quality below this is reported as failed (kTensor quality; see the doc).
    double min_quality = 0.75;
    /// kTensor: a sample's score saturates, g / (g + saturation) with g the RMS gradient
    /// across the rim, so that a few very strong texture edges do not outweigh a rim seen all
    /// the way round (Sobel units of the 8-bit image).
    double saturation = 50.0;
    /// Restarts of the coarse stage: the initial pose and the initial pose moved by
    /// ±restart_offset of the translation bound along each world axis (7 starts); the best
    /// `fine_modes` distinct optima are refined, the best wins, the next gives the margin.
    int restarts = 7;
    double restart_offset = 0.35;
    int fine_modes = 2;
    /// Two optima are distinct modes when their centres differ by at least this much or
    /// their axes by at least this angle.
    double mode_separation_m = 0.0025;
    double mode_separation_deg = 2.0;
    /// Coarse optima are one mode within coarse_merge times that distance and angle.
    double coarse_merge = 4.0;
    /// The opening is the container's top end: the best pose's rim is moved up its axis in
    /// steps of top_scan_step_m up to top_scan_max_m (0 disables); a peak at least
    /// top_scan_min_m up, scoring at least top_min_ratio of the start, after a dip to
    /// top_dip of its score, is refined and replaces the best pose when it stays above it.
    /// A coaxial pose below the opening (within top_axis_deg) is not a competitor.
    double top_scan_step_m = 0.002;
    double top_scan_max_m = 0.15;
    double top_scan_min_m = 0.006;
    double top_min_ratio = 0.6;
    double top_dip = 0.8;
    double top_axis_deg = 5.0;
    /// Trust: a fit is refused as ambiguous when its score margin over a competing mode is
    /// below this, or when fewer than min_stereo_support of its rim points are on edges in
    /// both images.
    double min_margin = 0.08;
    double min_stereo_support = 0.5;
    /// ... or when the standard error of the rim's stereo depth (from its points' scatter)
    /// exceeds this (m; 0 disables): half the 2 mm the planner needs. Two edges at different
    /// depths (a rim border and the liquid line) scatter the points (opening_fit.md).
    double max_depth_error_m = 0.001;
    /// Weight of the rim's near side (where its outward direction faces the camera: its
    /// borders lie over the cup's own outer wall and over the inside seen past the rim, next
    /// to edges of other heights) in the score and the second-border scan, relative to 1
    /// elsewhere; reached where the cosine between the outward direction and the view to the
    /// left camera exceeds near_side_ramp (opening_fit.md).
    double near_side_weight = 0.8;
    double near_side_ramp = 0.3;
    /// Stereo depth of the rim: iterations of moving the rim along the left camera's rays by
    /// the median disparity residual of its points (0 disables), measured where the rim's
    /// image normal is within acos(depth_min_normal_x) of the epipolar line, searching the
    /// edge within ±depth_window_px of the model in both images.
    int depth_iterations = 3;
    double depth_min_normal_x = 0.6;
    int depth_window_px = 3;
    /// Also turn the axis to the plane of the triangulated rim points.
    bool stereo_axis = true;
    /// The rim's second border: ring sizes scanned in steps of wall_scan_step_m; a peak of
    /// at least second_border_min of the first border's score.
    double wall_scan_step_m = 0.00025;
    double second_border_min = 0.3;
    /// ... and at least this far from the first in the image (closer borders blur into one
    /// edge: the rim is then fitted as one edge).
    double min_wall_px = 3.0;
    /// The given polyline is the rim's outer border: a pair of borders is accepted only when
    /// its outer one is within this relative size of the polyline.
    double outer_tolerance = 0.04;
    /// CMA-ES: population, iterations and initial step (fraction of the bounds) of the coarse
    /// stage, and the same for the fine stage; the seed makes it repeatable.
    int population = 16;
    int coarse_iterations = 60;
    double coarse_sigma = 0.3;
    int fine_iterations = 80;
    double fine_sigma = 0.03;
    uint32_t seed = 1;
    /// An optimum within this fraction of a bound counts as "at the bound" (a failure: the
    /// true opening is probably outside the search box).
    double bound_margin = 0.02;
  };

  /// P1, P2, R1 of the rectification (Rectifier) and the camera pose in the world.
  OpeningFitter(const cv::Matx34d& P1, const cv::Matx34d& P2, const cv::Matx33d& R1,
                const cv::Matx44d& T_world_camera, const Params& params);
  OpeningFitter(const Rectifier& rect, const cv::Matx44d& T_world_camera, const Params& params);
  OpeningFitter(const Rectifier& rect, const cv::Matx44d& T_world_camera);

  /// Camera pose update (the robot moved the camera); edges stay valid.
  void set_camera_pose(const cv::Matx44d& T_world_camera);

  /// Computes the edge images of a rectified pair (8-bit gray, same size). Reuses buffers.
  void set_images(const cv::Mat& left_rect, const cv::Mat& right_rect);

  /// Finds the pose within `bounds` of `T_world_container_init` that best aligns `shape` with
  /// the edges of the last set_images() pair. Deterministic. Throws InputError when no images
  /// were set or the shape has fewer than 3 points.
  OpeningFit fit(const OpeningShape& shape, const cv::Matx44d& T_world_container_init,
                 const OpeningBounds& bounds = {});

  /// Objective terms of one pose on the current images (for diagnostics and tests); `fine`
  /// selects the fine-stage edges. Returns per-image score and matched fraction.
  void evaluate(const OpeningShape& shape, const cv::Matx44d& T_world_container, bool fine,
                double& score_left, double& score_right, double& matched_left,
                double& matched_right, double scale = 1.0);

  /// Projects the shape (scaled about its centre) at a pose into the rectified left/right
  /// images, e.g. to draw a fit: project(shape, fit.T_world_container, l, r, fit.scale).
  void project(const OpeningShape& shape, const cv::Matx44d& T_world_container,
               std::vector<cv::Point2d>& left_px, std::vector<cv::Point2d>& right_px,
               double scale = 1.0) const;

  const Params& params() const { return params_; }

 private:
  struct Edges {
    cv::Mat feature[2];  ///< CV_32FC3 per image: kTensor (Jxx, Jxy, Jyy); kOriginal (ex, ey, 0)
  };
  void compute_edges(const cv::Mat& gray, int box_px, int gauss_px, cv::Mat& feature);
  /// Objective term of one image at the current rim_px_; `alignment` (optional) receives the
  /// mean alignment over all samples (the quality measure).
  double image_score(int side, const Edges& edges, double& matched, double* alignment = nullptr,
                     bool robust = false) const;
  /// -(robust score of both images) at normalised parameters x (1 when infeasible).
  double robust_objective(const double* x, bool fine);
  /// Fraction of rim points at the current rim_px_ on an edge in both images.
  double stereo_support(const Edges& edges) const;
  /// Projects every ring of the rim model (outer polyline, inner edge when wall_m > 0).
  void project_rings(const OpeningShape& shape, const cv::Matx44d& T, double scale, double wall_m);
  void prepare_samples(const OpeningShape& shape, const cv::Matx44d& T, double wall_m);
  void evaluate_rings(const OpeningShape& shape, const cv::Matx44d& T, bool fine,
                      double& score_left, double& score_right, double& matched_left,
                      double& matched_right, double scale, double wall_m);
  /// One local optimum of a restart: normalised parameters and objective.
  struct Mode {
    double x[8];
    double f;
    double wall_m;
    bool at_bound;
    cv::Vec3d centre, axis;
  };
  void describe(Mode& m) const;
  /// The quality (OpeningFit::quality) of a mode's pose.
  double mode_quality(const Mode& m, bool fine);
  /// Corrects the depth of parameters x by the rim's measured disparity (refine_depth).
  void refine_depth(double* x);
  /// Measures the rim's disparity at clamped parameters xc: fills depth_ratios_ (Z'/Z - 1),
  /// and rim_points_; returns the number of points.
  int measure_depth(const double* xc);
  /// After a one-edge fit at x: the size of the rim's other border (a second peak of the
  /// ring score within the bounds' wall range); outer scale and wall. False when none.
  bool find_second_border(const double* x, double& outer_scale, double& wall_m);
  /// Mean unblurred gradient across the current (one-ring) rim_px_, both images.
  double sharp_ring_score() const;
  /// The rim model at x moved up its axis (within the bounds): true with x at the highest
  /// clear peak of its score (opening_fit.md, "The opening is the top").
  bool climb_to_top(double* x);
  /// Two poses are one mode (centres within widen x mode_separation_m, axes within
  /// widen x mode_separation_deg).
  bool same_mode(const Mode& a, const Mode& b, double widen = 1.0) const;
  /// The clamped parameters lie on the search bounds (within bound_margin).
  bool at_bound(const double* xc) const;
  void pose_from_params(const double* x, cv::Matx44d& T, double& scale, double& wall) const;
  void clamp_to_bounds(const double* x_raw, double* x, double& penalty) const;
  double objective(const double* x, bool fine);
  void run_cmaes(double* x, int iterations, double sigma, bool fine, uint32_t seed);

  cv::Matx34d P_[2];
  cv::Matx33d R1_;
  cv::Matx44d T_camera_world_ = cv::Matx44d::eye();
  Params params_;
  bool has_images_ = false;
  cv::Size size_;
  Edges coarse_, fine_;
  // Workspace, reused between frames and evaluations.
  cv::Mat blurred_, gx_, gy_, prod_[3], prod_blur_[3];
  std::vector<cv::Point2d>
      rim_px_[2];                   ///< all rings, ring r at [r * ring_size_, (r + 1) * ring_size_)
  std::vector<double> rim_weight_;  ///< per rim_px_ point: 1, less on the near side
  int rings_ = 1;
  size_t ring_size_ = 0;
  std::vector<Mode> modes_;
  cv::Mat gx_fine_[2], gy_fine_[2];  ///< unblurred Sobel of the fine stage, per image
  std::vector<double> depth_ratios_, sorted_ratios_;
  std::vector<cv::Vec3d> rim_points_;  ///< triangulated rim points, rectified left frame
  cv::Vec3d camera_centre_w_{0, 0, 0};
  std::vector<int> samples_per_segment_[2];
  // Fit state: the shape, initial pose, bounds and parameter layout of the current fit.
  const OpeningShape* shape_ = nullptr;
  cv::Matx44d T_init_ = cv::Matx44d::eye();
  OpeningBounds bounds_;
  int dof_ = 6;  ///< 3 translation + n_rot_ rotation (+ 1 scale) (+ 1 wall)
  int n_rot_ = 3;
  bool fit_scale_ = false;
  bool robust_ = false;    ///< score the coarse way (saturated, alignment-weighted)
  double wall_now_m_ = 0;  ///< wall of the rim model being fitted (0: one edge)
  double shape_radius_m_ = 0;
  std::vector<double> profile_;
  cv::Vec3d rot_basis_[3];
  int evaluations_ = 0;
};

}  // namespace stereoflow
