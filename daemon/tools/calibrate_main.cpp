// stereoflow-calibrate: stereo calibration from chessboard pairs -> calib.yaml (docs/formats.md).
#include <cstdio>
#include <iostream>
#include <map>
#include <regex>
#include <string>

#include <CLI/CLI.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/calibration_io.hpp"
#include "daemon/tools/stereo_calibrator.hpp"

namespace {

constexpr int kExitInput = 2;

cv::Size parse_board(const std::string& s) {
  static const std::regex re(R"((\d+)\s*[xX*]\s*(\d+))");
  std::smatch m;
  if (!std::regex_match(s, m, re))
    throw stereoflow::InputError(
        "--board", "expected COLSxROWS of inner corners, e.g. 9x6, got \"" + s + "\"");
  return {std::stoi(m[1]), std::stoi(m[2])};
}

}  // namespace

int main(int argc, char** argv) {
  using namespace stereoflow;
  CLI::App app{
      "Calibrates a stereo pair from chessboard image pairs and writes calib.yaml (K1, D1, K2, "
      "D2,\n"
      "R, T; X_right = R*X_left + T, metres) for the stereoflow daemon and tools.\n\n"
      "INPUT is one of\n"
      "  - a directory with left*.jpg|png and right*.jpg|png (left03.jpg pairs with right03.jpg),\n"
      "  - a directory with left/ and right/ subdirectories (files matched by their number),\n"
      "    e.g. a daemon recording (stereoflowctl record DIR) made while a person shows a board,\n"
      "  - a cv::FileStorage list file with an \"imagelist\" alternating left, right (OpenCV's\n"
      "    stereo_calib.xml); names are relative to the list file or to --data-dir.\n\n"
      "It prints the pairs found and used, each skipped pair with the reason, the RMS "
      "reprojection\n"
      "error, the mean epipolar error after rectification (mean |y_left - y_right| of the "
      "corners,\n"
      "rectified as the daemon rectifies) and per-view errors. Good calibrations have both well\n"
      "under 1 px. Exit status: 0 ok, 2 bad input or too few usable pairs, 1 other failure.\n\n"
      "Example: stereoflow-calibrate /usr/share/doc/opencv-doc/examples/data/stereo_calib.xml \\\n"
      "           --board 9x6 --square 0.025 --out calib.yaml --preview check.png",
      "stereoflow-calibrate"};
  std::string input, board_text = "9x6", out = "calib.yaml", preview, strategy = "per-camera";
  std::string data_dir = "/usr/share/doc/opencv-doc/examples/data";
  StereoCalibrator::Params p;
  bool fisheye = false, no_rational = false, tangential = false, free_aspect = false;
  bool separate_focal = false, free_k3_k5 = false;
  int every = 1;
  app.add_option("input", input, "Directory of pairs or list file (see above)")->required();
  app.add_option("--board", board_text, "Inner corners of the chessboard, COLSxROWS")
      ->capture_default_str();
  app.add_option("--square", p.square_m, "Chessboard square size in metres (sets the scale of T)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_flag("--fisheye", fisheye, "Fisheye lens model (4 coefficients) instead of pinhole");
  app.add_option("--out,-o", out, "Output calibration file")->capture_default_str();
  app.add_option("--preview", preview,
                 "Write a rectified side-by-side PNG of the best pair with horizontal lines, to "
                 "check by eye that features lie on the same row in both halves");
  app.add_option("--min-pairs", p.min_pairs, "Fewer usable pairs than this is an error (exit 2)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--strategy", strategy,
                 "joint: one stereoCalibrate from initial guesses (OpenCV's stereo_calib sample);\n"
                 "per-camera: calibrateCamera per camera, then refine all jointly;\n"
                 "per-camera-fixed: calibrateCamera per camera, then only R, T")
      ->capture_default_str()
      ->check(CLI::IsMember({"joint", "per-camera", "per-camera-fixed"}));
  app.add_flag("--no-rational", no_rational,
               "Pinhole: 5-coefficient model instead of the rational one");
  app.add_flag("--tangential", tangential, "Pinhole: estimate tangential distortion (p1, p2)");
  app.add_flag("--free-aspect", free_aspect, "Pinhole: estimate fx and fy separately");
  app.add_flag("--separate-focal", separate_focal,
               "Pinhole, joint: do not force the same focal length");
  app.add_flag("--free-k3-k5", free_k3_k5,
               "Pinhole: also estimate k3 (and k4, k5 with the rational model)");
  app.add_option("--every", every,
                 "Use every Nth pair only (a daemon recording, `stereoflowctl record DIR`, holds\n"
                 "60 pairs a second; hold the board still at each pose: the cameras are not\n"
                 "synchronized, so a moving board gives inconsistent pairs)")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--data-dir", data_dir, "Fallback directory for names in a list file")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  try {
    p.board = parse_board(board_text);
    p.model = fisheye ? LensModel::kFisheye : LensModel::kPinhole;
    p.strategy = strategy == "joint"        ? CalibrationStrategy::kJoint
                 : strategy == "per-camera" ? CalibrationStrategy::kPerCameraThenJoint
                                            : CalibrationStrategy::kPerCameraFixed;
    p.rational_model = !no_rational;
    p.zero_tangent_dist = !tangential;
    p.fix_aspect_ratio = !free_aspect;
    p.same_focal_length = !separate_focal;
    p.fix_k3_k5 = !free_k3_k5;
    const StereoCalibrator calibrator(p);

    CalibrationPairList list = find_calibration_pairs(input, {data_dir});
    if (every > 1) {
      std::vector<CalibrationPair> kept;
      for (size_t i = 0; i < list.pairs.size(); i += static_cast<size_t>(every))
        kept.push_back(list.pairs[i]);
      list.pairs = std::move(kept);
    }
    std::cout << "input: " << input << "\n";
    for (const auto& problem : list.problems) std::cout << "not paired: " << problem << "\n";
    std::cout << "pairs found: " << list.pairs.size() << std::endl;

    const StereoCalibrator::Result res = calibrator.calibrate(list.pairs);
    for (const auto& rep : res.pairs)
      if (!rep.used) std::cout << "skipped: " << rep.name << ": " << rep.reason << "\n";
    std::cout << "pairs used: " << res.pairs_used << " of " << res.pairs_found << "\n";
    std::printf("RMS reprojection error: %.3f px\n", res.rms_px);
    std::printf("mean epipolar error after rectification: %.3f px\n", res.epipolar_mean_px);
    std::printf("baseline: %.4f m\n", res.calibration.baseline_m());
    std::printf("per view: %-32s %9s %9s %9s\n", "pair", "rms L px", "rms R px", "epi px");
    for (const auto& rep : res.pairs)
      if (rep.used)
        std::printf("          %-32s %9.3f %9.3f %9.3f\n", rep.name.c_str(), rep.rms_left_px,
                    rep.rms_right_px, rep.epipolar_mean_px);

    save_calibration(out, res.calibration);
    std::cout << "wrote " << out << "\n";
    if (!preview.empty() && res.best_pair >= 0) {
      const CalibrationPair* best = nullptr;
      for (const auto& pair : list.pairs)
        if (pair.name == res.pairs[res.best_pair].name) best = &pair;
      const cv::Mat l = cv::imread(best->left.string(), cv::IMREAD_COLOR);
      const cv::Mat r = cv::imread(best->right.string(), cv::IMREAD_COLOR);
      if (!cv::imwrite(preview, rectified_preview(res.calibration, l, r)))
        throw InputError(preview, "cannot write the preview image");
      std::cout << "wrote " << preview << " (rectified " << best->name << ")\n";
    }
  } catch (const InputError& e) {
    std::cerr << "stereoflow-calibrate: " << e.what() << "\n";
    return kExitInput;
  } catch (const std::exception& e) {
    std::cerr << "stereoflow-calibrate: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
