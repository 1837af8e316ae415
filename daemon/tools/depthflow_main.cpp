// stereoflow-depthflow: writes walking-people scenes and runs + evaluates the depth-flow
// pipeline offline on a sequence directory.
//
//   stereoflow-depthflow sim OUT [--people N] [--frames N] [--seed S] [--size WxH]
//                            [--supersample N] [--noise SIGMA]
//   stereoflow-depthflow eval SEQ [--config FILE] [--estimated] [--matcher bm|sgbm] [--frames N]
//                            [--flow dis|lk] [--preset ultrafast|fast|medium] [--log FILE]
//
// --config FILE: the pipeline's parameters from the `depth_flow` section of a daemon config
// file (docs/configuration.md); the other options override it.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <string>

#include <yaml-cpp/yaml.h>

#include "daemon/core/input_error.hpp"
#include "daemon/io/depth_flow_config.hpp"
#include "daemon/sim/walking_scene.hpp"
#include "daemon/tools/depth_flow_eval.hpp"

namespace {

int usage() {
  std::cerr << "usage:\n"
               "  stereoflow-depthflow sim OUT [--people N] [--frames N] [--seed S] [--size WxH]\n"
               "                           [--supersample N] [--noise SIGMA]\n"
               "  stereoflow-depthflow eval SEQ [--config FILE] [--estimated] [--matcher bm|sgbm] [--frames N]\n"
               "                           [--flow dis|lk] [--preset ultrafast|fast|medium] [--log FILE]\n";
  return 2;
}

int to_int(const std::string& s, const char* what) {
  char* end = nullptr;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (end == s.c_str() || *end) throw stereoflow::InputError(what, "not an integer: " + s);
  return static_cast<int>(v);
}

int run_sim(int argc, char** argv) {
  if (argc < 3) return usage();
  stereoflow::WalkingSceneParams p;
  const std::string out = argv[2];
  for (int i = 3; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) throw stereoflow::InputError(a, "needs a value");
      return argv[++i];
    };
    if (a == "--people") p.people = to_int(next(), "--people");
    else if (a == "--frames") p.frames = to_int(next(), "--frames");
    else if (a == "--seed") p.seed = static_cast<uint32_t>(to_int(next(), "--seed"));
    else if (a == "--supersample") p.supersample = to_int(next(), "--supersample");
    else if (a == "--noise") p.noise_sigma = std::stod(next());
    else if (a == "--size") {
      const std::string s = next();
      int w = 0, h = 0;
      if (std::sscanf(s.c_str(), "%dx%d", &w, &h) != 2) throw stereoflow::InputError("--size", "expected WxH");
      p.image_size = {w, h};
      p.focal_px *= w / 640.0;
    } else return usage();
  }
  stereoflow::WalkingScene scene(p);
  stereoflow::write_walking_sequence(scene, out);
  std::cout << "wrote " << p.frames << " frames with " << p.people << " people to " << out << "\n";
  return 0;
}

int run_eval(int argc, char** argv) {
  if (argc < 3) return usage();
  stereoflow::DepthFlowEvalOptions opt;
  std::string log_path;
  // The config file first, wherever it stands, so the other options override it.
  for (int i = 3; i + 1 < argc; ++i) {
    if (std::string(argv[i]) != "--config") continue;
    const YAML::Node root = YAML::LoadFile(argv[i + 1]);
    opt.pipeline = stereoflow::parse_depth_flow_config(root["depth_flow"], argv[i + 1]).pipeline;
  }
  for (int i = 3; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) throw stereoflow::InputError(a, "needs a value");
      return argv[++i];
    };
    if (a == "--config") next();  // read above
    else if (a == "--estimated") opt.use_odometry = false;
    else if (a == "--frames") opt.max_frames = to_int(next(), "--frames");
    else if (a == "--log") log_path = next();
    else if (a == "--matcher") {
      const std::string m = next();
      if (m == "bm") opt.pipeline.disparity.matcher = stereoflow::Disparity::Matcher::kBM;
      else if (m == "sgbm") opt.pipeline.disparity.matcher = stereoflow::Disparity::Matcher::kSGBM;
      else throw stereoflow::InputError("--matcher", "bm or sgbm");
    } else if (a == "--flow") {
      const std::string m = next();
      if (m == "dis") opt.pipeline.flow.method = stereoflow::DenseOpticalFlow::Method::kDIS;
      else if (m == "lk") opt.pipeline.flow.method = stereoflow::DenseOpticalFlow::Method::kLucasKanade;
      else throw stereoflow::InputError("--flow", "dis or lk");
    } else if (a == "--preset") {
      const std::string m = next();
      if (m == "ultrafast") opt.pipeline.flow.dis_preset = cv::DISOpticalFlow::PRESET_ULTRAFAST;
      else if (m == "fast") opt.pipeline.flow.dis_preset = cv::DISOpticalFlow::PRESET_FAST;
      else if (m == "medium") opt.pipeline.flow.dis_preset = cv::DISOpticalFlow::PRESET_MEDIUM;
      else throw stereoflow::InputError("--preset", "ultrafast, fast or medium");
    } else return usage();
  }
  std::ofstream log;
  if (!log_path.empty()) {
    log.open(log_path);
    if (!log) throw stereoflow::InputError(log_path, "cannot write");
  }
  const auto report = stereoflow::evaluate_depth_flow(argv[2], opt, log_path.empty() ? nullptr : &log);
  std::cout << "ego_motion: " << (opt.use_odometry ? "odometry" : "estimated") << "\n";
  stereoflow::print_report(report, std::cout);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return usage();
  try {
    const std::string cmd = argv[1];
    if (cmd == "sim") return run_sim(argc, argv);
    if (cmd == "eval") return run_eval(argc, argv);
    return usage();
  } catch (const std::exception& e) {
    std::cerr << "stereoflow-depthflow: " << e.what() << "\n";
    return 1;
  }
}
