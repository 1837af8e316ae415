// Ego-motion of the stereo rig between two frames and the "Relative 3D Depth Flow" of the
// depth-flow paper (§4.3): measured 3D motion minus the motion the rig's own movement induces.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/depth_flow.hpp"

namespace stereoflow {

/// Rigid motion of static points between frames, in the rectified-left camera frame:
/// X_t = R * X_{t-1} + t.
struct RigidMotion {
  cv::Matx33d R = cv::Matx33d::eye();
  cv::Vec3d t{0, 0, 0};
  cv::Vec3d apply(const cv::Vec3d& x) const { return R * x + t; }
};

/// Rotation angle of R (deg), in [0, 180].
double rotation_angle_deg(const cv::Matx33d& R);

/// Time-stamped odometry of the mobile base: poses T_odom_base (X_odom = T * X_base), or
/// twists (base-frame linear and angular velocity) integrated from the last pose. A fixed
/// ring of samples; queries interpolate (linear translation, slerp rotation).
class Odometry {
 public:
  explicit Odometry(size_t capacity = 512);
  /// Adds a pose. Samples must come in increasing time; an older one throws InputError.
  void add_pose(int64_t t_ns, const cv::Matx44d& T_odom_base);
  /// Adds a twist held constant since the previous sample (v in m/s and omega in rad/s, base
  /// frame); the first twist starts from the identity pose.
  void add_twist(int64_t t_ns, const cv::Vec3d& v_mps, const cv::Vec3d& omega_radps);
  /// Pose at t_ns, interpolated; false when t_ns is outside the buffered time span.
  bool pose_at(int64_t t_ns, cv::Matx44d& T_odom_base) const;
  bool empty() const { return size_ == 0; }
  size_t size() const { return size_; }
  void clear() {
    size_ = 0;
    head_ = 0;
  }

 private:
  struct Sample {
    int64_t t_ns;
    cv::Matx44d T;
  };
  const Sample& at(size_t i) const { return ring_[(head_ + i) % ring_.size()]; }
  std::vector<Sample> ring_;
  size_t head_ = 0, size_ = 0;
};

/// Relative 3D Depth Flow of one frame.
struct RelativeFlow {
  RigidMotion motion;           ///< ego-motion used (static points t-1 -> t)
  bool has_motion = false;      ///< false: no odometry and the estimate failed
  bool estimated = false;       ///< true: from the depth flow alone (no odometry)
  int inliers = 0;              ///< estimation inliers (0 for odometry taken as it is)
  int samples = 0;              ///< correspondences the estimate used
  bool has_odometry = false;    ///< odometry covered both capture times
  RigidMotion odometry_motion;  ///< what odometry alone predicts (identity without it)
  bool refined = false;         ///< motion = odometry refined on the static background
  /// Disagreement of `motion` with `odometry_motion`: |t - t_odom| (m) and the angle of
  /// R_odom^T R (deg); 0 unless refined.
  double correction_m = 0.0;
  double correction_deg = 0.0;
  cv::Mat velocity_mps;  ///< CV_32FC3 (P_t - (R P_{t-1} + t)) / dt, camera frame at t
  cv::Mat valid;         ///< CV_8UC1, the depth flow's validity (shared, not copied)
};

/// Ego-motion estimated from the depth flow by RANSAC over minimal 3-point rigid fits on a
/// grid of correspondences, refined by Gauss-Newton on the inliers with residuals weighted by
/// the stereo noise model (lateral noise grows with Z, depth noise with Z^2). With odometry
/// (and `refine_odometry`), odometry is the prior: it competes as a hypothesis, the others
/// must lie within `max_correction_*` of it, and the refined result is used; when the image
/// cannot confirm it (too few inliers, correction out of bounds) odometry is used as it is.
/// Camera vibration and mount flex, which odometry cannot see, are so cancelled. The random
/// generator is re-seeded every frame, so results repeat.
class EgoMotion {
 public:
  enum class Source {
    kAuto,       ///< odometry when it covers both capture times, else estimate
    kOdometry,   ///< odometry only (no ego-motion when missing)
    kEstimated,  ///< always estimate from the depth flow
  };

  struct Params {
    Source source = Source::kAuto;
    /// X_base = T_base_rect * X_rect: the rectified-left camera's pose on the base.
    cv::Matx44d T_base_rect = cv::Matx44d::eye();
    /// Grid step (px) of the correspondences the estimate samples.
    int sample_step_px = 8;
    /// RANSAC hypotheses.
    int ransac_iterations = 120;
    /// Inlier gate on the noise-normalised residual (sigmas).
    double inlier_sigmas = 3.0;
    /// Flow noise (px) and disparity noise (px) of one endpoint for the noise model.
    double flow_sigma_px = 0.3;
    double disparity_sigma_px = 0.3;
    /// Floor of the noise model (m), for near points.
    double min_sigma_m = 0.002;
    /// Fewest inliers (fraction of samples) that make the estimate acceptable.
    double min_inlier_fraction = 0.3;
    /// Gauss-Newton refinement iterations on the inliers.
    int refine_iterations = 4;
    /// Seed of the per-frame generator.
    uint32_t seed = 20240601u;
    /// Refine odometry's motion on the static background (false: odometry as it is).
    bool refine_odometry = true;
    /// Largest correction of odometry's motion per frame the refinement may make: translation
    /// (m) and rotation (deg). Camera shake (0.5 px RMS at f = 480 px is ~0.06 deg), mount
    /// flex and odometry noise stay below; a larger correction is a fit to something that
    /// moves (a walker filling the view), and odometry is kept.
    double max_correction_m = 0.02;
    double max_correction_deg = 0.3;
  };

  EgoMotion(const DisparityGeometry& geometry, const Params& params);

  /// Fills `out` for the depth flow `field` captured at t_prev_ns and t_ns. `odometry` may be
  /// null. The relative velocity of invalid pixels is zero.
  void process(const DepthFlowField& field, const Odometry* odometry, int64_t t_prev_ns,
               int64_t t_ns, RelativeFlow& out);

  /// Ego-motion from two base poses: static points move by inv(T_base_rect) inv(T_t) T_prev
  /// T_base_rect.
  RigidMotion from_poses(const cv::Matx44d& T_odom_base_prev,
                         const cv::Matx44d& T_odom_base_t) const;
  /// Robust estimate from the depth flow; false when too few inliers. With `prior`, the prior
  /// replaces the identity hypothesis and the result stays within max_correction_* of it
  /// (false otherwise).
  bool estimate(const DepthFlowField& field, RigidMotion& motion, int& inliers, int& samples,
                const RigidMotion* prior = nullptr);

  const Params& params() const { return params_; }

 private:
  struct Corr {
    cv::Vec3d p0, p1;
    cv::Vec3d ray;         // unit viewing ray of p1: depth noise lies along it
    double w_perp, w_ray;  // inverse variances across and along the ray
  };
  /// Inliers of m (mask filled when given). With `beat` >= 0 it stops as soon as m can no
  /// longer have more than `beat` inliers and then returns a count <= beat (mask partial):
  /// a RANSAC hypothesis that cannot win is not scored to the end.
  int count_inliers(const RigidMotion& m, std::vector<uint8_t>* mask, int beat = -1) const;
  double residual2(const Corr& c, const RigidMotion& m) const;
  bool within_correction(const RigidMotion& m, const RigidMotion& prior) const;

  DisparityGeometry geometry_;
  Params params_;
  std::mt19937 rng_;
  std::vector<Corr> corr_;
  std::vector<uint8_t> inlier_mask_, best_mask_;
};

}  // namespace stereoflow
