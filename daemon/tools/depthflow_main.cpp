// stereoflow-depthflow: writes walking-people scenes and runs + evaluates the depth-flow
// pipeline offline on a sequence directory.
//
//   stereoflow-depthflow sim OUT [--people N] [--frames N] [--seed S] [--size WxH] [--member SEED]
//                            [--supersample N] [--noise SIGMA] [--vibration PX]
//   stereoflow-depthflow eval SEQ [--config FILE] [--estimated] [--matcher bm|sgbm] [--frames N]
//                            [--flow dis|lk] [--preset ultrafast|fast|medium] [--log FILE]
//
// --config FILE: the pipeline's parameters from the `depth_flow` section of a daemon config
// file (docs/configuration.md); the other options override it.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <string>

#include <unistd.h>

#include <yaml-cpp/yaml.h>
#include <CLI/CLI.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/depth_flow_config.hpp"
#include "daemon/sim/walking_scene.hpp"
#include "daemon/tools/depth_flow_eval.hpp"

namespace {

using stereoflow::DenseOpticalFlow;
using stereoflow::Disparity;

int run_sim(const std::string& out, stereoflow::WalkingSceneParams p, const std::string& size) {
  if (!size.empty()) {
    int w = 0, h = 0;
    if (std::sscanf(size.c_str(), "%dx%d", &w, &h) != 2 || w < 16 || h < 16)
      throw stereoflow::InputError("--size", "expected WxH, got " + size);
    p.image_size = {w, h};
    p.focal_px *= w / 640.0;
  }
  stereoflow::WalkingScene scene(p);
  stereoflow::write_walking_sequence(scene, out);
  std::cout << "wrote " << p.frames << " frames with " << p.people << " people to " << out << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{
      "stereoflow-depthflow: the depth-flow pipeline offline (docs/algorithms/depth_flow.md).\n"
      "  sim OUT   writes a walking-people sequence (stereo images, calibration, the robot's\n"
      "            and the people's true motion) to the directory OUT\n"
      "  eval SEQ  runs the depth-flow pipeline on the sequence directory SEQ and prints its\n"
      "            scores against the truth (detection, velocity, ego-motion)\n"
      "  family    renders members of the walking scene family (held-out seeds >= 1000), runs\n"
      "            both ego-motion modes on each and prints the bars\n"
      "`stereoflow-depthflow sim --help` / `eval --help` list each command's options."};
  app.require_subcommand(1);

  stereoflow::WalkingSceneParams scene;
  std::string out, size;
  CLI::App* sim = app.add_subcommand("sim", "write a walking-people sequence");
  sim->add_option("OUT", out, "output sequence directory")->required();
  sim->add_option("--people", scene.people, "walking people, 0..3 (0: the static scene)")
      ->capture_default_str();
  sim->add_option("--frames", scene.frames, "frames per camera")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sim->add_option("--seed", scene.seed, "random seed")->capture_default_str();
  sim->add_option("--size", size,
                  "image size WxH (default 640x480; the focal length scales with W)");
  sim->add_option("--supersample", scene.supersample, "rays per pixel side")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sim->add_option("--noise", scene.noise_sigma, "image noise sigma, gray levels")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  sim->add_option("--vibration", scene.vibration_px, "camera shake, RMS image shift per axis, px")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  sim->add_option("--accel", scene.robot_accel_mps2,
                  "the base's forward acceleration, m/s^2 (< 0 brakes to a stop)")
      ->capture_default_str();
  sim->add_flag("--poster", scene.untextured_poster, "an untextured poster on the left wall");
  sim->add_flag("--stripes", scene.repetitive_wall,
                "a striped (repetitive) stretch of the right wall");
  sim->add_option("--lighting", scene.lighting_change,
                  "relative amplitude of a 0.4 Hz light change")
      ->check(CLI::Range(0.0, 0.99))
      ->capture_default_str();
  sim->add_option("--odometry-noise-m", scene.odometry_noise_m,
                  "odometry position noise per sample, m")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  sim->add_option("--odometry-noise-deg", scene.odometry_noise_deg,
                  "odometry heading noise per sample, deg")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  sim->add_option("--odometry-latency", scene.odometry_latency_s, "odometry latency, s")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  int64_t member = -1;
  sim->add_option(
         "--member", member,
         "write this member of the walking scene family (as `family` renders it; the scene\n"
         "options above but --frames and --size are then ignored)")
      ->check(CLI::NonNegativeNumber);

  std::string seq, config, log_path, matcher, flow, preset;
  bool estimated = false;
  int frames = -1;
  CLI::App* eval =
      app.add_subcommand("eval", "run and score the depth-flow pipeline on a sequence");
  eval->add_option("SEQ", seq, "sequence directory (as `sim` writes it)")
      ->required()
      ->check(CLI::ExistingDirectory);
  eval->add_option("--config", config,
                   "the pipeline's parameters from the depth_flow section of a daemon config file\n"
                   "(docs/configuration.md); the options below override it")
      ->check(CLI::ExistingFile);
  eval->add_flag(
      "--estimated", estimated,
      "estimate the ego-motion instead of feeding odometry.csv (or truth_rig.csv) as odometry");
  eval->add_option("--matcher", matcher, "disparity matcher")->check(CLI::IsMember({"bm", "sgbm"}));
  eval->add_option("--frames", frames, "at most this many frames")->check(CLI::PositiveNumber);
  eval->add_option("--flow", flow, "optical flow method")->check(CLI::IsMember({"dis", "lk"}));
  eval->add_option("--preset", preset, "DIS preset")
      ->check(CLI::IsMember({"ultrafast", "fast", "medium"}));
  eval->add_option("--log", log_path, "per-frame log (CSV) to this file");

  uint32_t family_first = 1000;
  int family_count = 6, family_frames = 45;
  std::string family_work;
  CLI::App* family = app.add_subcommand(
      "family",
      "render members of the walking scene family and print the bars (held-out seeds >= 1000)");
  family->add_option("--first", family_first, "first seed (parameters are chosen on seeds < 1000)")
      ->capture_default_str();
  family->add_option("--count", family_count, "members")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  family->add_option("--frames", family_frames, "frames per member")
      ->check(CLI::Range(2, 100000))
      ->capture_default_str();
  family->add_option("--work", family_work,
                     "directory for the rendered members (default: the temp directory)");

  CLI11_PARSE(app, argc, argv);
  try {
    if (sim->parsed()) {
      if (member >= 0)
        scene = stereoflow::walking_family_member(static_cast<uint32_t>(member), scene.frames);
      return run_sim(out, scene, size);
    }
    if (family->parsed()) {
      const std::filesystem::path work =
          family_work.empty() ? std::filesystem::temp_directory_path() /
                                    ("stereoflow_family_" + std::to_string(::getpid()))
                              : std::filesystem::path(family_work);
      std::filesystem::create_directories(work);
      const auto rep =
          stereoflow::evaluate_walking_family(family_first, family_count, family_frames, work,
                                              stereoflow::DepthFlowEvalOptions{}, &std::cout);
      if (family_work.empty()) std::filesystem::remove_all(work);
      stereoflow::print_family_report(rep, std::cout);
      return 0;
    }

    stereoflow::DepthFlowEvalOptions opt;
    if (!config.empty())
      opt.pipeline =
          stereoflow::parse_depth_flow_config(YAML::LoadFile(config)["depth_flow"], config)
              .pipeline;
    opt.use_odometry = !estimated;
    if (frames > 0) opt.max_frames = frames;
    if (!matcher.empty())
      opt.pipeline.disparity.matcher =
          matcher == "bm" ? Disparity::Matcher::kBM : Disparity::Matcher::kSGBM;
    if (!flow.empty())
      opt.pipeline.flow.method =
          flow == "dis" ? DenseOpticalFlow::Method::kDIS : DenseOpticalFlow::Method::kLucasKanade;
    if (!preset.empty()) {
      const std::map<std::string, int> presets = {
          {"ultrafast", cv::DISOpticalFlow::PRESET_ULTRAFAST},
          {"fast", cv::DISOpticalFlow::PRESET_FAST},
          {"medium", cv::DISOpticalFlow::PRESET_MEDIUM}};
      opt.pipeline.flow.dis_preset = presets.at(preset);
    }
    std::ofstream log;
    if (!log_path.empty()) {
      log.open(log_path);
      if (!log) throw stereoflow::InputError(log_path, "cannot write");
    }
    const auto report =
        stereoflow::evaluate_depth_flow(seq, opt, log_path.empty() ? nullptr : &log);
    std::cout << "ego_motion: " << (opt.use_odometry ? "odometry" : "estimated") << "\n";
    stereoflow::print_report(report, std::cout);
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "stereoflow-depthflow: " << e.what() << "\n";
    return 1;
  }
}
