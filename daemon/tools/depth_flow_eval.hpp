// Offline run and evaluation of the depth-flow pipeline on a walking-scene sequence directory
// (KITTI-2015-style scene-flow metrics plus detection, tracking and false-positive rates).
#pragma once

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <map>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/depth_flow_pipeline.hpp"
#include "daemon/sim/walking_scene.hpp"

namespace stereoflow {

/// KITTI outlier rule: |error| > abs_px AND |error| > rel * |truth|.
struct OutlierRule {
  double abs_px = 3.0;
  double rel = 0.05;
  bool is_outlier(double err, double truth_magnitude) const {
    return err > abs_px && err > rel * truth_magnitude;
  }
};

/// Accumulated KITTI-style scene-flow statistics. Rates are over pixels where both the
/// estimate and the truth are defined; densities say how many truth pixels had an estimate.
struct SceneFlowStats {
  int64_t d1_n = 0, d1_out = 0, d1_truth = 0;
  int64_t d2_n = 0, d2_out = 0;
  int64_t fl_n = 0, fl_out = 0, fl_truth = 0;
  int64_t sf_n = 0, sf_out = 0, sf_truth = 0;
  double epe3d_sum_m = 0.0;
  int64_t epe3d_n = 0;
  double d1() const { return d1_n ? static_cast<double>(d1_out) / d1_n : 0.0; }
  double d2() const { return d2_n ? static_cast<double>(d2_out) / d2_n : 0.0; }
  double fl() const { return fl_n ? static_cast<double>(fl_out) / fl_n : 0.0; }
  double sf() const { return sf_n ? static_cast<double>(sf_out) / sf_n : 0.0; }
  double epe3d_m() const { return epe3d_n ? epe3d_sum_m / static_cast<double>(epe3d_n) : 0.0; }
  double d1_density() const { return d1_truth ? static_cast<double>(d1_n) / d1_truth : 0.0; }
  double fl_density() const { return fl_truth ? static_cast<double>(fl_n) / fl_truth : 0.0; }
  double sf_density() const { return sf_truth ? static_cast<double>(sf_n) / sf_truth : 0.0; }
};

/// Adds one frame's comparison to `stats`. Estimates: disparity at t (CV_32F, invalid <= 0),
/// backward flow + validity, and the depth-flow field (its motion_px[2] gives d(P_{t-1})).
/// Truth: disparity at t, D2 (disparity at t-1 of the same point), backward flow + validity.
/// EPE3D compares the 3D motion P_t - P_{t-1} with the truth triangulated by `geometry`.
void accumulate_scene_flow(const cv::Mat& disparity, const cv::Mat& flow, const cv::Mat& flow_valid,
                           const DepthFlowField* field, const cv::Mat& truth_disp,
                           const cv::Mat& truth_disp_prev, const cv::Mat& truth_flow,
                           const cv::Mat& truth_flow_valid, const DisparityGeometry& geometry,
                           const OutlierRule& rule, SceneFlowStats& stats);

/// Disparity bad-pixel rate: share of pixels with truth > 0 and an estimate whose error
/// exceeds threshold_px; `density` receives the share of truth pixels with an estimate.
/// Pixels without an estimate count as bad when `invalid_is_bad`.
double bad_pixel_rate(const cv::Mat& disparity, const cv::Mat& truth, double threshold_px,
                      bool invalid_is_bad, double* density = nullptr);

/// Options of an evaluation run.
struct DepthFlowEvalOptions {
  DepthFlowPipeline::Params pipeline;
  /// true: feed odometry.csv (or, without it, truth_rig.csv) as odometry; false: estimated.
  bool use_odometry = true;
  int max_frames = -1;
  OutlierRule rule;
  /// A person counts as visible when this share of the image shows them.
  double min_visible_fraction = 0.01;
  /// ... and as moving above this speed, m/s.
  double min_moving_speed_mps = 0.3;
  /// A tracked object matches a person when its centroid is this close to the body centre, m.
  double match_gate_m = 0.8;
  /// Frames a track must have been confirmed before its velocity is scored.
  int velocity_warmup_frames = 5;
};

/// What an evaluation run measured.
struct DepthFlowEvalReport {
  int frames = 0;
  SceneFlowStats scene_flow;
  int person_frames = 0;        ///< (person, frame) pairs visible and moving
  int detected_frames = 0;      ///< ... of them matched by a confirmed track
  int raw_detected_frames = 0;  ///< ... matched by a single-frame detection
  int velocity_samples = 0;
  double velocity_error_mean_mps = 0.0;
  double velocity_error_median_mps = 0.0;
  double velocity_within_0_2 = 0.0;  ///< share of samples with error <= 0.2 m/s
  int frames_with_objects = 0;       ///< frames reporting at least one object
  int frames_with_unmatched = 0;     ///< frames reporting an object within the gate of no person
  /// Frames in which a person has two or more reported objects within the gate (a duplicate
  /// track of one walker: not a false track, but one object too many).
  int frames_with_duplicates = 0;
  double ego_translation_error_m = 0.0;  ///< mean per-frame |t_est - t_true|
  double ego_rotation_error_deg = 0.0;   ///< mean per-frame rotation angle of R_est^T R_true
  int ego_frames = 0, ego_estimated_frames = 0;
  /// With odometry: frames whose odometry motion the image refined, and the mean per-frame
  /// error of odometry's own prediction (before the refinement) against the true rig motion.
  int ego_refined_frames = 0;
  double odometry_translation_error_m = 0.0;
  double odometry_rotation_error_deg = 0.0;
  int odometry_frames = 0;
  double mean_ms_per_frame = 0.0;  ///< pipeline time (not asserted anywhere)
  std::map<int, int> id_switches;  ///< person id -> number of distinct track ids matched

  double detection_rate() const {
    return person_frames ? static_cast<double>(detected_frames) / person_frames : 1.0;
  }
  double static_rate() const {
    return frames ? 1.0 - static_cast<double>(frames_with_objects) / frames : 1.0;
  }
  /// Share of frames reporting a track that matches no person (the false-track share; on a
  /// static scene every reported track is false).
  double false_track_rate() const {
    return frames ? static_cast<double>(frames_with_unmatched) / frames : 0.0;
  }
};

/// Runs the pipeline over SEQ (rectifying with calib.yaml) and compares with the truth files
/// written by write_walking_sequence. `log` (may be null) receives one CSV line per frame.
/// Throws InputError when files are missing or malformed.
DepthFlowEvalReport evaluate_depth_flow(const std::filesystem::path& seq_dir,
                                        const DepthFlowEvalOptions& options, std::ostream* log);

/// Prints the report as "key: value" lines.
void print_report(const DepthFlowEvalReport& report, std::ostream& out);

/// A run over members of the walking scene family (walking_family_member), each evaluated
/// with odometry (odometry.csv: noisy and late) and with estimated ego-motion.
struct WalkingFamilyReport {
  struct Member {
    WalkingSceneParams scene;
    DepthFlowEvalReport mode[2];  ///< [0] odometry, [1] estimated
  };
  std::vector<Member> members;
  /// Per ego-motion mode ([0] odometry, [1] estimated), summed over the members.
  struct Totals {
    int static_frames = 0, static_false = 0;  ///< static members: frames, frames with a track
    int slow_frames = 0, slow_false = 0;      ///< slowly moving base, nobody walking
    int person_frames = 0, detected = 0;      ///< people members
    int velocity_samples = 0;
    double velocity_error_sum_mps = 0.0;
    double static_false_rate() const {
      return static_frames ? static_cast<double>(static_false) / static_frames : 0.0;
    }
    double slow_false_rate() const {
      return slow_frames ? static_cast<double>(slow_false) / slow_frames : 0.0;
    }
    double detection_rate() const {
      return person_frames ? static_cast<double>(detected) / person_frames : 1.0;
    }
    double velocity_error_mps() const {
      return velocity_samples ? velocity_error_sum_mps / velocity_samples : 0.0;
    }
  } totals[2];
};

/// Renders members first_seed .. first_seed + count - 1 with `frames` frames into work_dir
/// (one sequence directory per seed, removed after its evaluation), evaluates each in both
/// ego-motion modes with `options` (use_odometry is set per mode) and sums the bars. `progress`
/// (may be null) gets one line per member.
WalkingFamilyReport evaluate_walking_family(uint32_t first_seed, int count, int frames,
                                            const std::filesystem::path& work_dir,
                                            const DepthFlowEvalOptions& options,
                                            std::ostream* progress);

/// Prints the family's bars as "key: value" lines (false-track share on static and slow
/// scenes, detection share, velocity error; each mode) with the limits.
void print_family_report(const WalkingFamilyReport& report, std::ostream& out);

}  // namespace stereoflow
