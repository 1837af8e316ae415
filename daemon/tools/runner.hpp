// The offline runner: the daemon's pouring pipeline over a sequence directory, every pair
// processed, control requests applied at their times (docs/formats.md).
#pragma once

#include <filesystem>
#include <functional>
#include <string>

#include "daemon/io/pipeline_config.hpp"

namespace stereoflow {

struct RunOptions {
  std::filesystem::path sequence;
  std::filesystem::path out;
  std::filesystem::path config;   ///< empty: SEQ/config.yaml when it exists, else defaults
  bool no_seq_config = false;     ///< ignore SEQ/config.yaml (a recording's daemon configuration)
  std::filesystem::path control;  ///< empty: SEQ/control.yaml when it exists
  bool no_control = false;        ///< ignore control.yaml
  bool pair_by_time = false;      ///< ignore SEQ/pairs.csv (a recording's live pairs)
  bool no_state = false;          ///< ignore SEQ/state/ (a recording's flow stage states)
  bool write_points = false;      ///< OUT/points/NNNNNN.csv
  /// Non-empty: a debugging mosaic (debug_view.hpp) of every debug_every-th left frame is
  /// written as DIR/NNNNNN.png.
  std::filesystem::path debug_images;
  int debug_every = 10;
  /// Called every ~1 s of processing with (frames done, frames total).
  std::function<void(size_t, size_t)> progress;
};

struct RunStats {
  size_t left_frames = 0, right_frames = 0;
  size_t results = 0, paired = 0, with_flow = 0;
  size_t control_entries = 0;
  /// Cameras whose flow stage started from SEQ/state/<side>.bin (a daemon recording's).
  int states_loaded = 0;
  bool seq_config = false;  ///< the configuration came from SEQ/config.yaml
  double seconds = 0;       ///< wall time of the processing (informational)
};

/// Runs the pipeline; writes OUT/results.csv (and OUT/points). Throws InputError for bad
/// input (missing files, size mismatches, malformed calib/CSV/YAML, non-monotonic time).
RunStats run_sequence(const RunOptions& options);

}  // namespace stereoflow
