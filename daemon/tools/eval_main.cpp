// stereoflow-eval SEQ OUT: scores an offline run against the sequence's ground truth.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <limits>

#include <yaml-cpp/yaml.h>
#include <CLI/CLI.hpp>
#include <opencv2/imgcodecs.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/tools/dynamics_eval.hpp"
#include "daemon/tools/evaluator.hpp"
#include "daemon/tools/results_io.hpp"
#include "plot_render.hpp"

using namespace stereoflow;

int main(int argc, char** argv) {
  CLI::App app{
      "Scores the results of stereoflow-run (OUT/results.csv, OUT/points/) against the ground "
      "truth "
      "of a synthetic sequence (SEQ/truth.csv, SEQ/truth_points/).\n"
      "Reports flow recall and false-positive rate over every truth-flow / truth-no-flow frame "
      "(frames within 0.1 s of a true flow change excluded), the flow-on and flow-off latency of "
      "each true change (to the first of three consecutive result rows in the new state), the "
      "average-position error (median and p95, horizontal and vertical, and the "
      "signed bias along the camera's optical axis), point precision and coverage.",
      "stereoflow-eval"};
  std::string seq, out, json, plot_path, point_errors;
  EvalOptions opt;
  app.add_option("SEQ", seq, "sequence directory with truth.csv")->required();
  app.add_option("OUT", out, "results directory written by stereoflow-run")->required();
  app.add_option("--json", json, "also write the scores as one JSON object to this file");
  app.add_option("--plot", plot_path,
                 "write the average flow x/y over time (paper Fig. 4) as a PNG");
  app.add_option("--transition-exclusion-s", opt.transition_exclusion_s,
                 "seconds around a true flow change not scored for detection")
      ->capture_default_str();
  app.add_option("--latency-confirm-rows", opt.latency_confirm_rows,
                 "a flow change is followed once this many consecutive result rows say it")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  app.add_option("--coverage-radius-m", opt.coverage_radius_m,
                 "a truth point is covered when a flow point is this close (m)")
      ->capture_default_str();
  app.add_option("--point-errors", point_errors,
                 "write one CSV row per scored point: its rectified-left pixel and disparity, its "
                 "disparity and range error against the truth point nearest in the image, and that "
                 "truth point's horizontal image velocity (px/s)");
  CLI11_PARSE(app, argc, argv);
  opt.point_errors_csv = point_errors;
  try {
    const EvalReport rep = evaluate_run(seq, out, opt);
    std::cout << format_report(rep);
    // The stream model (SEQ/truth_dynamics.csv, OUT/dynamics.csv), when both are there.
    const DynamicsReport dyn = evaluate_dynamics(seq, out);
    if (dyn.scored) std::cout << format_dynamics_report(dyn);
    if (!json.empty()) {
      std::ofstream f(json);
      if (!f) throw InputError(json, "cannot open for writing");
      std::string j = report_json(rep);
      if (!j.empty() && j.back() == '}') j.pop_back();
      f << j << ", " << dynamics_json_fields(dyn) << "}\n";
    }
    if (!plot_path.empty()) {
      // The paper's Fig. 4: average flow x and y relative to the receiver's opening centre,
      // gaps where no flow was seen; the ground truth drawn under the measurement.
      cv::Vec3d centre(0, 0, 0);
      const auto scene = std::filesystem::path(seq) / "scene.yaml";
      if (std::filesystem::exists(scene)) {
        const YAML::Node n = YAML::LoadFile(scene.string());
        const YAML::Node c = n["receiver"] ? n["receiver"]["centre"] : YAML::Node();
        if (c && c.IsSequence() && c.size() == 3)
          for (int i = 0; i < 3; ++i) centre[i] = c[i].as<double>();
      }
      const double nan = std::numeric_limits<double>::quiet_NaN();
      plot::Series mx{"x measured", plot::trajectory_color_x(), {}, {}};
      plot::Series my{"y measured", plot::trajectory_color_y(), {}, {}};
      plot::Series tx{"x truth", cv::Scalar(230, 200, 170), {}, {}};
      plot::Series ty{"y truth", cv::Scalar(170, 190, 240), {}, {}};
      for (const auto& r : read_results(std::filesystem::path(out) / "results.csv")) {
        mx.x.push_back(r.t_ns * 1e-9);
        my.x.push_back(r.t_ns * 1e-9);
        mx.y.push_back(r.flow ? r.avg[0] - centre[0] : nan);
        my.y.push_back(r.flow ? r.avg[1] - centre[1] : nan);
      }
      for (const auto& t : read_truth(std::filesystem::path(seq) / "truth.csv")) {
        tx.x.push_back(t.t_ns * 1e-9);
        ty.x.push_back(t.t_ns * 1e-9);
        tx.y.push_back(t.flow ? t.avg[0] - centre[0] : nan);
        ty.y.push_back(t.flow ? t.avg[1] - centre[1] : nan);
      }
      plot::PlotOptions po;
      po.title = "average flow position relative to the receiver opening: " + rep.scenario;
      po.y_label = "position [m]";
      po.line_thickness_px = 2;
      cv::Mat img;
      plot::render_line_plot({tx, ty, mx, my}, po, img);
      if (!cv::imwrite(plot_path, img)) throw InputError(plot_path, "cannot write PNG");
      std::cout << "plot                " << plot_path << "\n";
    }
  } catch (const InputError& e) {
    std::cerr << "stereoflow-eval: " << e.what() << "\n";
    return 2;
  } catch (const YAML::Exception& e) {
    std::cerr << "stereoflow-eval: scene.yaml: " << e.what() << "\n";
    return 2;
  }
  return 0;
}
