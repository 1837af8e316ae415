// Ballistic model of the poured stream from its 3D points: exit point and velocity, where it
// crosses a plane (the receiver's rim), with the fit's residual and inlier share.
// See docs/algorithms/stream_model.md.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/opening_fit.hpp"

namespace stereoflow {

/// A plane in the world: the points x with normal . (x - point) = 0.
struct StreamPlane {
  cv::Vec3d point{0, 0, 0};
  cv::Vec3d normal{0, 0, 1};  ///< need not be unit; must not be horizontal
};

/// The rim plane of a fitted opening: through its centre, normal to its axis.
StreamPlane opening_plane(const OpeningFit& fit);

/// What the fit could say.
enum class StreamFitStatus : uint8_t {
  kNoPoints = 0,      ///< nothing to fit
  kTooShort = 1,      ///< too few points or too little height to fit a fall
  kNotBallistic = 2,  ///< no falling parabola explains most points (blobs, a plume, clutter)
  kBallistic = 3,     ///< a falling parabola with a resolved horizontal speed
  kVertical = 4,      ///< a vertical line: the horizontal speed is below what the shape resolves
};
const char* to_string(StreamFitStatus s);

/// One update's stream model. World frame (z up), metres, seconds.
/// The curve: p(d) = origin + d * direction + (c0 + c1 d + c2 d^2) * z, with d the horizontal
/// travel from `origin` along `direction` (unit, horizontal); a parcel at d has flown
/// d / horizontal_speed since d = 0.
struct StreamFit {
  StreamFitStatus status = StreamFitStatus::kNoPoints;
  int n_points = 0;           ///< points fitted (this update and the history, after thinning)
  int n_inliers = 0;          ///< within Params::inlier_distance_m of the curve
  double inlier_share = 0;    ///< n_inliers / n_points
  double residual_rms_m = 0;  ///< RMS distance of the inliers to the curve
  double height_span_m = 0;   ///< z extent of the inliers (of all points when not fitted)
  cv::Vec3d origin{0, 0, 0};  ///< z = 0; the curve's horizontal reference
  cv::Vec3d direction{0, 0, 0};
  double c0 = 0, c1 = 0, c2 = 0;
  double horizontal_speed_mps = 0;  ///< v_h = sqrt(g / (-2 c2)) (kBallistic; 0 when vertical)
  /// Travel d at the exit and at the inliers' downstream end (kBallistic).
  double exit_travel_m = 0, end_travel_m = 0;
  /// Start of the stream: the apex, or the curve at the inliers' top when that is more than
  /// Params::apex_tolerance_m below it, or at the exit point when one is set
  /// (StreamModel::set_exit_point).
  cv::Vec3d exit_point{0, 0, 0};
  /// Velocity of the parcel leaving now (kBallistic only): the curve's at the exit plus the
  /// exit's own horizontal motion.
  cv::Vec3d exit_velocity{0, 0, 0};
  /// The exit's horizontal velocity from its track over the last updates (the container
  /// moving), when known.
  cv::Vec3d exit_motion{0, 0, 0};
  bool exit_motion_known = false;
  double exit_speed_mps = 0;     ///< |exit_velocity|; kBallistic only
  bool exit_from_spout = false;  ///< exit_point from the set exit point
  bool landing_valid = false;    ///< the curve reaches the landing plane below the exit
  /// Where the parcel leaving now will cross the plane: the curve's crossing moved by the
  /// exit's motion over the fall time (kVertical: the crossing).
  cv::Vec3d landing_point{0, 0, 0};
  cv::Vec3d crossing_point{0, 0, 0};  ///< where the fitted curve crosses the plane now
  double landing_sigma_m = 0;         ///< 1-sigma horizontal radius, from the fit's covariance
  double landing_speed_mps = 0;       ///< speed of the parcel leaving now there (kBallistic)
  double fall_time_s = 0;             ///< exit -> landing (kBallistic)
  bool landing_extrapolated = false;  ///< the plane lies below the lowest inlier

  bool fitted() const {
    return status == StreamFitStatus::kBallistic || status == StreamFitStatus::kVertical;
  }
  /// Curve point and velocity at travel d (kBallistic).
  cv::Vec3d point_at(double d) const;
  cv::Vec3d velocity_at(double d) const;
};

/// Appends `cap` of `in` to `out` (all of them when there are no more), stratified along the
/// height: each of 64 bands of z between the lowest and the highest point keeps its share of
/// the points (within one), in the points' own order, whatever that order. O(n), no allocation
/// beyond `out`'s capacity.
void thin_by_height(const std::vector<cv::Point3f>& in, size_t cap, std::vector<cv::Point3f>& out);

/// Fits the stream per stereo update from the points of that update and a short history.
/// Robust: RANSAC over three points drawn from the top, middle and bottom thirds of the
/// stream's height, then iteratively reweighted least squares (Tukey) on the distance to the
/// curve. Buffers are sized at construction; update() allocates nothing.
class StreamModel {
 public:
  struct Params {
    double gravity_mps2 = 9.81;  ///< along world -z
    /// Previous updates whose points join the fit, and how old they may be.
    int history_updates = 2;
    double history_max_age_s = 0.05;
    /// Points fitted per update, this update's and the history's together: each of the
    /// history_updates + 1 updates keeps an equal share of them, stratified along the height
    /// beyond it (thin_by_height). The fit's cost is linear in the points.
    int max_fit_points = 450;
    /// Fewer points, or a smaller z extent: kTooShort.
    int min_points = 20;
    double min_height_span_m = 0.03;
    /// Distance to the curve within which a point is an inlier (point noise + stream radius).
    double inlier_distance_m = 0.004;
    /// Below this share of inliers: kNotBallistic.
    double min_inlier_share = 0.5;
    int ransac_iterations = 64;
    int ransac_points = 256;    ///< points the hypotheses are scored on
    int refine_iterations = 6;  ///< Sampson-weighted (first-order distance) least squares
    int odr_iterations = 4;     ///< then orthogonal-distance Gauss-Newton steps
    /// A top of the inliers within this height of the fitted apex is the apex (exit velocity
    /// horizontal): a smaller drop from the exit is not resolved. Large, because the top of
    /// the visible stream is often not the spout (a planner's cone starts below it, the
    /// container hides it).
    double apex_tolerance_m = 0.03;
    /// Weight of a known exit point (set_exit_point) in the fit, as a share of the points'.
    double exit_point_weight = 0.25;
    /// Horizontal travel of the inliers below which the stream is vertical.
    double min_horizontal_travel_m = 0.006;
    /// The exit's motion is fitted over the exits of the ballistic updates within this window
    /// (0: not at all), when they span at least min_span.
    double exit_motion_window_s = 0.1;
    double exit_motion_min_span_s = 0.03;
    /// The window for a known exit point's positions (set_exit_point: a container's pose,
    /// exact), shorter: a least-squares slope lags a changing motion by half its window.
    double spout_motion_window_s = 0.035;
    /// Landing plane height when no plane is set (NaN: no landing without a plane).
    double landing_z_m = std::numeric_limits<double>::quiet_NaN();
  };

  StreamModel();
  explicit StreamModel(const Params& p);

  /// points: world frame, this update's stream points. `out` is overwritten.
  void update(const std::vector<cv::Point3f>& points, int64_t t_ns, StreamFit& out);
  /// The plane the landing point is computed on (the receiver's rim plane); replaces landing_z_m.
  void set_landing_plane(const StreamPlane& p) {
    plane_ = p;
    has_plane_ = true;
  }
  void clear_landing_plane() { has_plane_ = false; }
  /// The spout when known (the source container's spout, from its pose): the exit is taken on
  /// the curve at its horizontal position instead of at the top of the points.
  void set_exit_point(const cv::Vec3d& p) {
    exit_ = p;
    has_exit_ = true;
    has_line_ = false;
  }
  /// The line the spout lies on, from `apex` along `axis` (a planner's cone from the spout
  /// along the stream; its apex may sit upstream of the spout): the exit is where the fitted
  /// curve first meets the line below the apex, and its motion is fitted over
  /// Params::exit_motion_window_s (a planner moves its cone at its request rate).
  void set_exit_line(const cv::Vec3d& apex, const cv::Vec3d& axis) {
    line_apex_ = apex;
    line_axis_ = cv::normalize(axis);
    has_line_ = true;
    has_exit_ = false;
  }
  void clear_exit_point() {
    has_exit_ = false;
    has_line_ = false;
  }
  /// The stereo rig that measured the points (world): a point's distance to the curve counts
  /// its offset along the viewing ray from `camera_centre` by baseline / range, the ratio of
  /// stereo's lateral to its range error. Without a viewpoint the distance is isotropic.
  void set_viewpoint(const cv::Vec3d& camera_centre, double baseline_m) {
    view_ = camera_centre;
    baseline_ = baseline_m;
    has_view_ = baseline_m > 0;
  }
  void clear_viewpoint() { has_view_ = false; }
  /// Forgets the history.
  void reset();
  const Params& params() const { return params_; }
  /// Points kept per update: Params::max_fit_points shared by this update and the history.
  int points_per_update() const;
  /// Keeps the history unless the buffer sizes change.
  void set_params(const Params& p);

 private:
  void fit(StreamFit& out);
  bool track_exit(const cv::Vec3d& exit, cv::Vec3d& velocity);
  bool landing_plane(StreamPlane& p) const;

  Params params_;
  // History ring: slot k holds one update's (thinned) points and its time.
  std::vector<std::vector<cv::Point3f>> slots_;
  std::vector<int64_t> slot_t_;
  int next_slot_ = 0;
  // Work buffers (sized at construction).
  std::vector<cv::Vec3d> pts_;
  std::vector<double> w_, tmp_, d2_;
  std::vector<cv::Vec3d> ray_;  // unit viewing ray per point (zero: isotropic)
  std::vector<double> shrink_;  // 1 - (lateral / range error)^2 per point
  cv::Vec3d view_{0, 0, 0};
  double baseline_ = 0;
  bool has_view_ = false;
  std::vector<int> subset_;
  StreamPlane plane_;
  bool has_plane_ = false;
  cv::Vec3d exit_{0, 0, 0};
  bool has_exit_ = false;
  cv::Vec3d line_apex_{0, 0, 0}, line_axis_{0, 0, -1};
  bool has_line_ = false;
  int64_t t_ns_ = 0;  // of the update being fitted
  struct ExitSample {
    int64_t t_ns;
    double x, y;
  };
  static constexpr int kMotion = 8;
  std::array<ExitSample, kMotion> motion_{};
  int motion_next_ = 0, motion_n_ = 0;
};

}  // namespace stereoflow
