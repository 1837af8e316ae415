// Scores the stream model of an offline run (OUT/dynamics.csv, OUT/results.csv) against the
// scene's stream truth (SEQ/truth_dynamics.csv, SEQ/scene.yaml): landing point, its lead over
// the average flow position, exit speed, flow speed and rate.
#pragma once

#include <filesystem>
#include <string>

namespace stereoflow {

struct DynamicsEvalOptions {
  /// A frame is scored once the truth stream has left the spout without a break for this
  /// long (a continuous stream down to the rim; its fall takes ~0.16 s).
  double settle_s = 0.2;
  /// Path moves (scene.yaml) shorter than this are not lead events.
  double min_move_m = 0.02;
};

/// Relative errors are |estimate / truth - 1|; distances in metres; NaN where nothing could be
/// scored.
struct DynamicsReport {
  bool scored = false;    ///< both SEQ/truth_dynamics.csv and OUT/dynamics.csv exist
  int stream_frames = 0;  ///< rows with a settled truth stream
  int ballistic_frames = 0, vertical_frames = 0, not_ballistic_frames = 0, too_short_frames = 0;
  int landing_frames = 0;  ///< of the stream rows, with a predicted landing point
  double landing_median_m = 0, landing_p95_m = 0;  ///< horizontal, on the rim plane
  double landing_sigma_median_m = 0;               ///< the reported 1-sigma
  /// The fitted stream's crossing of the rim plane against the true stream's crossing now.
  int crossing_frames = 0;
  double crossing_median_m = 0, crossing_p95_m = 0;
  int exit_frames = 0;  ///< with an exit speed
  double exit_speed_error_median = 0, exit_speed_error_p95 = 0;
  int speed_frames = 0, texture_frames = 0;  ///< with a flow speed; of which from the texture
  double flow_speed_error_median = 0;        ///< against the truth speed at the rim plane
  int rate_frames = 0;
  double rate_error_median = 0;
  double rate_ratio_median = 0;              ///< estimate / truth (signed view of the error)
  int lead_events = 0;                       ///< path moves with both series crossing half way
  double lead_median_s = 0, lead_min_s = 0;  ///< average's half-way time - landing's
};

/// Evaluates; `scored` false when a file is missing. Throws InputError for malformed files.
DynamicsReport evaluate_dynamics(const std::filesystem::path& seq_dir,
                                 const std::filesystem::path& out_dir,
                                 const DynamicsEvalOptions& options = {});
std::string format_dynamics_report(const DynamicsReport& r);
/// The fields as `"key": value` pairs, comma-separated, for report_json's object.
std::string dynamics_json_fields(const DynamicsReport& r);

}  // namespace stereoflow
