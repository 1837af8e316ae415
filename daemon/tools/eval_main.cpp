// stereoflow-eval SEQ OUT: scores an offline run against the sequence's ground truth.
#include <cstdio>
#include <fstream>
#include <iostream>

#include <CLI/CLI.hpp>
#include <opencv2/imgcodecs.hpp>
#include <yaml-cpp/yaml.h>

#include "daemon/core/input_error.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/tools/evaluator.hpp"
#include "daemon/tools/results_io.hpp"
#include "daemon/tools/trajectory_plot.hpp"

using namespace stereoflow;

int main(int argc, char** argv) {
  CLI::App app{
      "Scores the results of stereoflow-run (OUT/results.csv, OUT/points/) against the ground truth "
      "of a synthetic sequence (SEQ/truth.csv, SEQ/truth_points/).\n"
      "Reports flow recall and false-positive rate (frames within 0.1 s of a true flow change "
      "excluded), the average-position error (median and p95, horizontal and vertical, and the "
      "signed bias along the camera's optical axis), point precision and coverage.",
      "stereoflow-eval"};
  std::string seq, out, json, plot;
  EvalOptions opt;
  app.add_option("SEQ", seq, "sequence directory with truth.csv")->required();
  app.add_option("OUT", out, "results directory written by stereoflow-run")->required();
  app.add_option("--json", json, "also write the scores as one JSON object to this file");
  app.add_option("--plot", plot, "write the average flow x/y over time (paper Fig. 4) as a PNG");
  app.add_option("--transition-exclusion-s", opt.transition_exclusion_s,
                 "seconds around a true flow change not scored for detection")
      ->capture_default_str();
  app.add_option("--coverage-radius-m", opt.coverage_radius_m,
                 "a truth point is covered when a flow point is this close (m)")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  try {
    const EvalReport rep = evaluate_run(seq, out, opt);
    std::cout << format_report(rep);
    if (!json.empty()) {
      std::ofstream f(json);
      if (!f) throw InputError(json, "cannot open for writing");
      f << report_json(rep) << "\n";
    }
    if (!plot.empty()) {
      std::vector<TrajectorySample> measured, truth;
      for (const auto& r : read_results(std::filesystem::path(out) / "results.csv"))
        measured.push_back({r.t_ns * 1e-9, r.avg, r.flow});
      for (const auto& t : read_truth(std::filesystem::path(seq) / "truth.csv"))
        truth.push_back({t.t_ns * 1e-9, t.avg, t.flow});
      TrajectoryPlotOptions po;
      po.title = "average flow position relative to the receiver - " + rep.scenario;
      const auto scene = std::filesystem::path(seq) / "scene.yaml";
      if (std::filesystem::exists(scene)) {
        const YAML::Node n = YAML::LoadFile(scene.string());
        // The paper plots positions relative to the centre of the receiver's opening.
        const YAML::Node c = n["receiver"] ? n["receiver"]["centre"] : YAML::Node();
        if (c && c.IsSequence() && c.size() == 3)
          for (int i = 0; i < 3; ++i) po.reference[i] = c[i].as<double>();
      }
      if (!cv::imwrite(plot, render_trajectory_plot(measured, truth, po)))
        throw InputError(plot, "cannot write PNG");
      std::cout << "plot                " << plot << "\n";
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
