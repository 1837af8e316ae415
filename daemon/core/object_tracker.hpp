// Tracking of moving objects over frames: ids and a constant-velocity Kalman filter per object
// (as 6D-Vision filters position and velocity per point), ego-motion compensated.
#pragma once

#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "daemon/core/ego_motion.hpp"
#include "daemon/core/moving_objects.hpp"

namespace stereoflow {

/// A tracked moving object, in the rectified-left camera frame of the current frame.
struct TrackedObject {
  int id = 0;
  cv::Vec3f position_m{0, 0, 0};             ///< filtered centroid
  cv::Vec3f velocity_mps{0, 0, 0};           ///< filtered velocity relative to the static world
  cv::Vec3f min_m{0, 0, 0}, max_m{0, 0, 0};  ///< extent of the last matched detection
  cv::Rect bbox_px;
  int points = 0;
  float confidence = 0.f;  ///< 0..1: share of frames with a detection, lowered while coasting
  int age_frames = 0;      ///< frames since the track started
  int misses = 0;          ///< consecutive frames without a detection
  /// true once `confirm_hits` consistent detections in a row were seen (it stays so); false:
  /// a tentative track (see ObjectTracker::Params::tentative_hits).
  bool confirmed = false;
};

/// Greedy nearest-neighbour association with a metric gate, a 6-state Kalman filter per
/// track (position, velocity; measurement = detection centroid and mean velocity), tracks
/// confirmed after `confirm_hits` consistent detections in a row (each one's velocity within
/// `consistency_sigmas` of the track's prediction), reported as tentative (unconfirmed) from
/// `tentative_hits` consistent detections on, and dropped after `max_misses` misses.
/// Track states are carried into the new camera frame with the ego-motion before prediction.
class ObjectTracker {
 public:
  struct Params {
    /// Association gate on the predicted-to-detected centroid distance, m.
    float gate_m = 0.8f;
    /// White-acceleration process noise, m/s^2 (people keep their pace).
    float accel_sigma_mps2 = 0.7f;
    /// Measurement noise of a detection's centroid (m) and mean velocity (m/s) across the
    /// viewing ray; along the ray they grow with the depth noise of stereo (see below).
    float position_sigma_m = 0.08f;
    float velocity_sigma_mps = 0.25f;
    /// Disparity noise (px) of an object's mean depth: the along-ray centroid noise is
    /// z^2 / (f B) * this, and the along-ray velocity noise sqrt(2) * that / dt.
    float disparity_sigma_px = 0.1f;
    /// Consistent detections in a row needed before a track is reported (multi-frame
    /// confirmation: noise that only seems to move flickers, a walker keeps its velocity).
    int confirm_hits = 3;
    /// Consistent detections in a row from which a not yet confirmed track is reported as
    /// tentative (confirmed = false), so a walker counts from its first frames; only while it
    /// has been detected in every frame since it started. 0: only confirmed tracks are
    /// reported; values >= confirm_hits mean the same.
    int tentative_hits = 2;
    /// A detection is consistent with its track when its velocity lies within this many
    /// sigmas (RMS over the three axes of the innovation normalised by its covariance) of the
    /// track's predicted velocity; an inconsistent one restarts the count (the filter still
    /// takes it). 0 disables the test.
    float consistency_sigmas = 3.0f;
    /// Consecutive misses after which a track is dropped.
    int max_misses = 5;
    /// Coasting tracks are still reported for this many missed frames.
    int report_misses = 1;
  };

  /// `geometry` gives f and B for the depth-noise model.
  ObjectTracker(const DisparityGeometry& geometry, const Params& params);

  /// Advances all tracks by dt_s under `ego` (static points t-1 -> t), associates
  /// `detections`, and writes the reportable tracks (confirmed and tentative) to `out`
  /// (cleared, capacity kept).
  void update(const std::vector<MovingObject>& detections, const RigidMotion& ego, double dt_s,
              std::vector<TrackedObject>& out);
  /// Drops all tracks (ids keep counting up).
  void reset();
  const Params& params() const { return params_; }
  size_t track_count() const { return tracks_.size(); }

 private:
  using Vec6 = Eigen::Matrix<double, 6, 1>;
  using Mat6 = Eigen::Matrix<double, 6, 6>;
  struct Track {
    TrackedObject obj;
    Vec6 x;
    Mat6 P;
    int hits = 0;
    int consistent_hits = 0;  // consecutive consistent detections (the confirmation count)
  };
  void predict(Track& t, const RigidMotion& ego, double dt) const;
  Mat6 measurement_noise(const MovingObject& d, double dt) const;
  /// Updates the filter; returns whether the detection's velocity was consistent with the
  /// prediction (see Params::consistency_sigmas).
  bool correct(Track& t, const MovingObject& d, double dt) const;

  DisparityGeometry geometry_;
  Params params_;
  int next_id_ = 1;
  std::vector<Track> tracks_;
  std::vector<int> det_track_;
  std::vector<uint8_t> track_used_;
};

}  // namespace stereoflow
