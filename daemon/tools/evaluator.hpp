// Scores an offline run (OUT/) against a sequence's ground truth (SEQ/truth.csv,
// SEQ/truth_points/): flow detection, flow-on/off latency, average flow position, point
// precision and coverage.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace stereoflow {

struct EvalOptions {
  /// Frames within this time of a change of the true flow state are not scored for detection
  /// (the temporal filter needs a few frames to follow; the 0.1 s).
  double transition_exclusion_s = 0.1;
  /// A truth point counts as covered when a result point lies within this distance.
  double coverage_radius_m = 0.01;
  /// The detector has followed a true flow change once this many consecutive result rows say
  /// the new state (docs/algorithms/synthetic_scenes.md, "Scoring").
  int latency_confirm_rows = 3;
  /// When set, one CSV row per scored point is written here (frame, its rectified-left pixel
  /// and disparity, its disparity and range error against the truth point nearest in the
  /// image, and that truth point's horizontal image velocity).
  std::filesystem::path point_errors_csv;
};

/// Latency of the detector after each change of the true flow state of one kind (flow starts,
/// or flow stops): from the first truth row in the new state to the first of
/// `latency_confirm_rows` consecutive result rows in that state. An event whose detector never
/// confirms the new state before the truth changes again (or the sequence ends) is censored:
/// its latency is the time it was watched, a lower bound. A state that lasts fewer than
/// `latency_confirm_rows` rows is no event.
struct FlowLatency {
  std::vector<double> latencies_s;  ///< one per event, in time order
  int censored = 0;                 ///< events whose latency is only a lower bound
  double median_s = 0, p95_s = 0;   ///< NaN when there was no event
};

/// One scored row: its time, the truth's flow state and the result's.
struct FlowStateRow {
  int64_t t_ns = 0;
  bool truth_flow = false;
  bool result_flow = false;
};

/// Flow-on (`to_flow` true) or flow-off latencies over rows in time order.
FlowLatency flow_latency(const std::vector<FlowStateRow>& rows, bool to_flow, int confirm_rows);

/// The scores. Distances in metres; rates in [0, 1]; NaN where nothing could be scored.
struct EvalReport {
  std::string scenario;          ///< from SEQ/scene.yaml when present
  int frames = 0;                ///< rows scored (results matched to truth by index)
  int excluded = 0;              ///< rows near a truth state change
  int truth_flow_frames = 0;     ///< eligible rows where the truth has flow
  int truth_no_flow_frames = 0;  ///< eligible rows where it has none
  double recall = 0;             ///< detected / truth_flow_frames
  /// detected / truth_no_flow_frames: every no-flow truth row (before the first pour, in
  /// pauses, after the last, the whole of a no-flow scene) away from a change.
  double false_positive_rate = 0;
  FlowLatency flow_on, flow_off;  ///< per true change of the flow state
  int position_frames = 0;        ///< rows with flow in both, used for the position errors
  double horizontal_median_m = 0, horizontal_p95_m = 0;
  double vertical_median_m = 0, vertical_p95_m = 0;
  double depth_bias_median_m = 0;  ///< signed, along the camera's optical axis (+ = too far)
  bool has_points = false;         ///< OUT/points and SEQ/truth_points were both present
  int points_scored = 0;
  double point_precision_median_m = 0, point_precision_p95_m = 0;
  /// Each result point against the truth point nearest to it in the image (the smallest angle
  /// between their rays from the left camera): the image error (that angle times the point's
  /// range) and the range error (the point's range minus the truth point's; + = too far), which
  /// separate where a point is seen from its disparity.
  double point_image_error_median_m = 0;
  double point_range_error_median_m = 0, point_range_error_median_abs_m = 0;
  /// The same pairs in disparity (px, the default rectification of SEQ/calib.yaml): the
  /// point's f·B/z minus the truth point's (z along the rectified optical axis; + = too near).
  double point_disparity_error_median_px = 0, point_disparity_error_median_abs_px = 0;
  double coverage = 0;  ///< covered truth points / truth points (frames with results)
};

/// Evaluates OUT against SEQ. Throws InputError for missing or malformed files and for results
/// whose rows do not match the truth (index and t_ns).
EvalReport evaluate_run(const std::filesystem::path& seq_dir, const std::filesystem::path& out_dir,
                        const EvalOptions& options = {});

/// A human-readable table.
std::string format_report(const EvalReport& r);
/// One JSON object (for scripts that build docs/benchmarks.md).
std::string report_json(const EvalReport& r);

}  // namespace stereoflow
