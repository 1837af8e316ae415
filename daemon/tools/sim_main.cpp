// stereoflow-sim: writes synthetic pouring sequences (docs/formats.md sequence directory with
// truth, scene.yaml and control.yaml). See docs/algorithms/synthetic_scenes.md.
#include <cmath>
#include <cstdio>
#include <iostream>
#include <string>

#include <CLI/CLI.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/control_script.hpp"
#include "daemon/sim/pouring_scene.hpp"
#include "daemon/tools/progress.hpp"

namespace {

std::string names_line() {
  std::string s;
  for (const auto& n : stereoflow::pouring_scenario_names()) s += (s.empty() ? "" : ", ") + n;
  return s;
}

// The family member; seconds < 0: the scenario's own duration.
stereoflow::PouringScenario scenario_of(const std::string& name, uint64_t seed, double seconds) {
  return stereoflow::pouring_family_member(name, seed, seconds > 0 ? seconds : 0);
}

void write_one(const std::string& name, uint64_t seed, double seconds, const std::string& out,
               bool jpg, stereoflow::PlannerProtocol protocol, int64_t right_offset_ns) {
  using namespace stereoflow;
  const PouringScenario s = scenario_of(name, seed, seconds);
  PouringWriteOptions opt;
  opt.image_ext = jpg ? "jpg" : "png";
  opt.protocol = protocol;
  opt.right_offset_ns = right_offset_ns;
  Progress progress(name, "frames");
  opt.progress = [&](int64_t done, int64_t total) {
    if (done % 10 == 0 || done == total) progress.update(done, total);
  };
  write_pouring_sequence(out, s, seed, opt);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "stereoflow-sim: writes a synthetic pouring sequence (raw stereo images, calib.yaml,\n"
      "frames.csv, truth.csv, truth_points/, scene.yaml, control.yaml) for stereoflow-run and\n"
      "stereoflow-eval. Scenarios: " +
      names_line()};
  std::string scenario = "water_path", out, protocol = "paper", control_out;
  uint64_t seed = 1;
  double seconds = -1, right_offset_ms = -1;
  bool list = false, all = false, jpg = false;
  app.add_option("--scenario", scenario, "scenario name (see --list)")->capture_default_str();
  app.add_option("--seed", seed,
                 "family member and noise seed (1: the reference member); the same seed writes "
                 "byte-identical files")
      ->capture_default_str();
  app.add_option("--out", out, "output sequence directory (with --all: a directory of them)");
  app.add_option("--seconds", seconds,
                 "duration in seconds of the scenario's path and pours (default: the scenario's "
                 "own); a member's approach and retreat come on top");
  app.add_option(
         "--protocol", protocol,
         "the planner's ROI protocol written to control.yaml: paper (the paper's upright "
         "image cone, widened to hold the arc, and a cone along the pouring direction on "
         "the points), chord (one cone from the spout along the stream's chord) or container "
         "(chord plus the source container and its poses every 10 ms)")
      ->capture_default_str();
  app.add_option("--control-out", control_out,
                 "write only the planner's control script of --protocol to this file (no images)");
  app.add_option("--right-offset-ms", right_offset_ms,
                 "the right camera's capture delay behind the left one, in [0, one frame) ms "
                 "(default: the member's own draw; 0: synchronized cameras up to the jitter)");
  app.add_flag("--list", list, "print the scenario names and exit");
  app.add_flag("--all", all, "write every scenario into OUT/<name>");
  app.add_flag("--jpg", jpg, "write JPEG images (like MJPEG cameras) instead of PNG");
  CLI11_PARSE(app, argc, argv);
  try {
    if (app.count("--seconds") && !(seconds > 0.1)) {
      throw stereoflow::InputError("--seconds", "must be > 0.1");
    }
    if (list) {
      for (const auto& n : stereoflow::pouring_scenario_names()) {
        const auto s = stereoflow::pouring_scenario(n);
        std::printf("%-16s %-7s %5.2f s\n", n.c_str(), stereoflow::to_string(s.material),
                    s.duration_s);
      }
      return 0;
    }
    const stereoflow::PlannerProtocol proto = stereoflow::planner_protocol(protocol);
    const int64_t right_offset_ns =
        right_offset_ms < 0 ? -1 : static_cast<int64_t>(std::llround(right_offset_ms * 1e6));
    if (!control_out.empty()) {
      const stereoflow::PouringScene scene(scenario_of(scenario, seed, seconds), seed);
      stereoflow::save_control_script(control_out, scene.planner_requests(proto));
      return 0;
    }
    if (out.empty()) {
      std::fprintf(stderr, "stereoflow-sim: --out is required (see --help)\n");
      return 2;
    }
    if (all) {
      for (const auto& n : stereoflow::pouring_scenario_names())
        write_one(n, seed, seconds, out + "/" + n, jpg, proto, right_offset_ns);
    } else {
      write_one(scenario, seed, seconds, out, jpg, proto, right_offset_ns);
    }
  } catch (const stereoflow::InputError& e) {
    std::fprintf(stderr, "stereoflow-sim: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "stereoflow-sim: %s\n", e.what());
    return 1;
  }
  return 0;
}
