// stereoflow-run SEQ --out OUT: the daemon's pouring pipeline over a recorded or synthetic
// sequence, every pair processed, control requests applied at their times.
#include <cstdio>
#include <iostream>

#include <CLI/CLI.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/tools/progress.hpp"
#include "daemon/tools/runner.hpp"

using namespace stereoflow;

int main(int argc, char** argv) {
  CLI::App app{
      "Runs stereoflow's pouring pipeline offline over a sequence directory (calib.yaml, "
      "frames.csv, left/, right/) exactly as the daemon runs it live: each camera's flow detector "
      "sees its own frames in capture order, frames are paired by capture time (a daemon "
      "recording: "
      "as the live run paired them, SEQ/pairs.csv), each flow detector starts from the live one's "
      "state at the recording's start when SEQ/state/ holds it, the daemon's configuration "
      "SEQ/config.yaml is used unless --config names another, and the requests in SEQ/control.yaml "
      "(ROI, camera pose, runtime parameters, flow restarts) are applied from the first frame at "
      "or after their time. Writes OUT/results.csv (one row per left frame) and, with --points, "
      "OUT/points/NNNNNN.csv (world-frame flow points).",
      "stereoflow-run"};
  RunOptions opt;
  std::string seq, out, config, control;
  bool quiet = false;
  app.add_option("SEQ", seq, "sequence directory")->required();
  app.add_option("--out,-o", out, "results directory (created)")->required();
  app.add_option(
      "--config,-c", config,
      "YAML config (the daemon's; see docs/configuration.md); default: SEQ/config.yaml if "
      "there (a daemon recording's), else the defaults");
  app.add_flag("--no-seq-config", opt.no_seq_config,
               "ignore SEQ/config.yaml: the defaults unless --config");
  app.add_option("--control", control, "control script to apply instead of SEQ/control.yaml");
  app.add_flag("--no-control", opt.no_control, "ignore SEQ/control.yaml");
  app.add_flag("--pair-by-time", opt.pair_by_time,
               "ignore SEQ/pairs.csv (a recording's live pairs): pair by time");
  app.add_flag("--no-state", opt.no_state,
               "ignore SEQ/state/ (a recording's flow stage states): the flow stages start afresh");
  app.add_flag("--points", opt.write_points, "write OUT/points/NNNNNN.csv per frame");
  std::string debug;
  app.add_option(
      "--debug-images", debug,
      "write a debugging mosaic (rectified frames + ROI, flow images, this frame's motion "
      "in red, motion that shows the background again (vacated) in blue, matches in green, "
      "blocks the change cue suppresses as rigid motion outlined in magenta) of "
      "every N-th frame as DIR/NNNNNN.png");
  app.add_option("--debug-every", opt.debug_every, "N for --debug-images")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_flag("--quiet,-q", quiet, "no progress on stderr");
  CLI11_PARSE(app, argc, argv);
  opt.sequence = seq;
  opt.out = out;
  opt.config = config;
  opt.control = control;
  opt.debug_images = debug;
  Progress progress("stereoflow-run", "frames");
  if (!quiet)
    opt.progress = [&progress](size_t done, size_t total) {
      progress.update(static_cast<int64_t>(done), static_cast<int64_t>(total));
    };
  try {
    const RunStats s = run_sequence(opt);
    if (s.seq_config)
      std::printf("config: SEQ/config.yaml (the daemon's at the recording's start)\n");
    if (s.states_loaded > 0)
      std::printf(
          "flow state: %d camera(s) continue from SEQ/state/ (the live flow stages at the "
          "recording's start)\n",
          s.states_loaded);
    std::printf(
        "frames %zu left, %zu right; %zu results (%zu paired, %zu with flow); "
        "%zu control entries; %.1f s (%.0f pairs/s incl. image decoding)\n",
        s.left_frames, s.right_frames, s.results, s.paired, s.with_flow, s.control_entries,
        s.seconds, s.seconds > 0 ? s.results / s.seconds : 0.0);
  } catch (const InputError& e) {
    std::fprintf(stderr, "\nstereoflow-run: %s\n", e.what());
    return 2;
  }
  return 0;
}
