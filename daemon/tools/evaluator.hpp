// Scores an offline run (OUT/) against a sequence's ground truth (SEQ/truth.csv,
// SEQ/truth_points/): flow detection, average flow position, point precision and coverage.
#pragma once

#include <filesystem>
#include <string>

namespace stereoflow {

struct EvalOptions {
  /// Frames within this time of a change of the true flow state are not scored for detection
  /// (the temporal filter needs a few frames to follow; the 0.1 s).
  double transition_exclusion_s = 0.1;
  /// A truth point counts as covered when a result point lies within this distance.
  double coverage_radius_m = 0.01;
};

/// The scores. Distances in metres; rates in [0, 1]; NaN where nothing could be scored.
struct EvalReport {
  std::string scenario;           ///< from SEQ/scene.yaml when present
  int frames = 0;                 ///< rows scored (results matched to truth by index)
  int excluded = 0;               ///< rows near a truth state change
  int truth_flow_frames = 0;      ///< eligible rows where the truth has flow
  int truth_no_flow_frames = 0;   ///< eligible rows where it has none
  double recall = 0;              ///< detected / truth_flow_frames
  double false_positive_rate = 0; ///< detected / truth_no_flow_frames
  int position_frames = 0;        ///< rows with flow in both, used for the position errors
  double horizontal_median_m = 0, horizontal_p95_m = 0;
  double vertical_median_m = 0, vertical_p95_m = 0;
  double depth_bias_median_m = 0; ///< signed, along the camera's optical axis (+ = too far)
  bool has_points = false;        ///< OUT/points and SEQ/truth_points were both present
  int points_scored = 0;
  double point_precision_median_m = 0, point_precision_p95_m = 0;
  double coverage = 0;            ///< covered truth points / truth points (frames with results)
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
