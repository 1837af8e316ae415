// stereoflow-depthflow: writes walking-people scenes and runs + evaluates the depth-flow
// pipeline offline on a sequence directory.
//
//   stereoflow-depthflow sim OUT [--people N] [--frames N] [--seed S] [--size WxH]
//                            [--supersample N] [--noise SIGMA] [--vibration PX]
//   stereoflow-depthflow eval SEQ [--config FILE] [--estimated] [--matcher bm|sgbm] [--frames N]
//                            [--flow dis|lk] [--preset ultrafast|fast|medium] [--log FILE]
//
// --config FILE: the pipeline's parameters from the `depth_flow` section of a daemon config
// file (docs/configuration.md); the other options override it.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <map>
#include <string>

#include <CLI/CLI.hpp>
#include <yaml-cpp/yaml.h>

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
      "`stereoflow-depthflow sim --help` / `eval --help` list each command's options."};
  app.require_subcommand(1);

  stereoflow::WalkingSceneParams scene;
  std::string out, size;
  CLI::App* sim = app.add_subcommand("sim", "write a walking-people sequence");
  sim->add_option("OUT", out, "output sequence directory")->required();
  sim->add_option("--people", scene.people, "walking people, 0..3 (0: the static scene)")->capture_default_str();
  sim->add_option("--frames", scene.frames, "frames per camera")->check(CLI::PositiveNumber)->capture_default_str();
  sim->add_option("--seed", scene.seed, "random seed")->capture_default_str();
  sim->add_option("--size", size, "image size WxH (default 640x480; the focal length scales with W)");
  sim->add_option("--supersample", scene.supersample, "rays per pixel side")->check(CLI::PositiveNumber)
      ->capture_default_str();
  sim->add_option("--noise", scene.noise_sigma, "image noise sigma, gray levels")->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  sim->add_option("--vibration", scene.vibration_px, "camera shake, RMS image shift per axis, px")
      ->check(CLI::NonNegativeNumber)->capture_default_str();

  std::string seq, config, log_path, matcher, flow, preset;
  bool estimated = false;
  int frames = -1;
  CLI::App* eval = app.add_subcommand("eval", "run and score the depth-flow pipeline on a sequence");
  eval->add_option("SEQ", seq, "sequence directory (as `sim` writes it)")->required()->check(CLI::ExistingDirectory);
  eval->add_option("--config", config,
                   "the pipeline's parameters from the depth_flow section of a daemon config file\n"
                   "(docs/configuration.md); the options below override it")
      ->check(CLI::ExistingFile);
  eval->add_flag("--estimated", estimated, "estimate the ego-motion instead of feeding truth_rig.csv as odometry");
  eval->add_option("--matcher", matcher, "disparity matcher")->check(CLI::IsMember({"bm", "sgbm"}));
  eval->add_option("--frames", frames, "at most this many frames")->check(CLI::PositiveNumber);
  eval->add_option("--flow", flow, "optical flow method")->check(CLI::IsMember({"dis", "lk"}));
  eval->add_option("--preset", preset, "DIS preset")->check(CLI::IsMember({"ultrafast", "fast", "medium"}));
  eval->add_option("--log", log_path, "per-frame log (CSV) to this file");

  CLI11_PARSE(app, argc, argv);
  try {
    if (sim->parsed()) return run_sim(out, scene, size);

    stereoflow::DepthFlowEvalOptions opt;
    if (!config.empty())
      opt.pipeline = stereoflow::parse_depth_flow_config(YAML::LoadFile(config)["depth_flow"], config).pipeline;
    opt.use_odometry = !estimated;
    if (frames > 0) opt.max_frames = frames;
    if (!matcher.empty()) opt.pipeline.disparity.matcher = matcher == "bm" ? Disparity::Matcher::kBM : Disparity::Matcher::kSGBM;
    if (!flow.empty())
      opt.pipeline.flow.method = flow == "dis" ? DenseOpticalFlow::Method::kDIS : DenseOpticalFlow::Method::kLucasKanade;
    if (!preset.empty()) {
      const std::map<std::string, int> presets = {{"ultrafast", cv::DISOpticalFlow::PRESET_ULTRAFAST},
                                                  {"fast", cv::DISOpticalFlow::PRESET_FAST},
                                                  {"medium", cv::DISOpticalFlow::PRESET_MEDIUM}};
      opt.pipeline.flow.dis_preset = presets.at(preset);
    }
    std::ofstream log;
    if (!log_path.empty()) {
      log.open(log_path);
      if (!log) throw stereoflow::InputError(log_path, "cannot write");
    }
    const auto report = stereoflow::evaluate_depth_flow(seq, opt, log_path.empty() ? nullptr : &log);
    std::cout << "ego_motion: " << (opt.use_odometry ? "odometry" : "estimated") << "\n";
    stereoflow::print_report(report, std::cout);
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "stereoflow-depthflow: " << e.what() << "\n";
    return 1;
  }
}
