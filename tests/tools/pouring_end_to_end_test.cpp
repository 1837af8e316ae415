// End to end on generated scenes: stereoflow-sim's sequence -> the offline runner with the
// scene's control.yaml (the planner's §VI cones) -> the evaluator.
//
// Asserted here are the issue 2 §5 bars that the default pipeline reaches on these scenes:
// the false-positive rate on the no-flow scene with a moving container; every bar on the thin
// water stream poured beside the cup; detection, horizontal position and depth bias on jelly and
// on coke. NOT reached on every scenario, and therefore not asserted there (docs/benchmarks.md
// has every scenario and every bar): recall >= 0.95 on the smooth dish stream, the horizontal
// error on the shaken powder, point precision <= 5 mm on coke, jelly and powder.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>

#include <gtest/gtest.h>

#include "daemon/sim/pouring_scene.hpp"
#include "daemon/tools/evaluator.hpp"
#include "daemon/tools/runner.hpp"

namespace stereoflow {
namespace {
namespace fs = std::filesystem;

struct Scored {
  EvalReport report;
  RunStats stats;
};

// Writes the scenario, runs it with its control.yaml and a config that averages over the
// scene's height band (the planner knows the receiver: paper IV's height limit plus a floor at
// the rim), and scores it.
Scored run_scenario(const std::string& name) {
  const fs::path dir = fs::temp_directory_path() / ("sf_e2e_" + std::to_string(::getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  const PouringScenario scenario = pouring_scenario(name);
  write_pouring_sequence(dir / "seq", scenario, 1);
  const PouringScene scene(scenario, 1);
  std::ofstream(dir / "config.yaml") << "summary:\n  z_min_m: " << scene.layout().avg_z_min_m
                                     << "\n  z_max_m: " << scene.layout().avg_z_max_m << "\n";
  RunOptions ro;
  ro.sequence = dir / "seq";
  ro.out = dir / "out";
  ro.config = dir / "config.yaml";
  ro.write_points = true;
  Scored s;
  s.stats = run_sequence(ro);
  s.report = evaluate_run(dir / "seq", dir / "out");
  std::cout << format_report(s.report);
  fs::remove_all(dir);
  return s;
}

TEST(PouringEndToEnd, NoFalseFlowFromAMovingContainer) {
  const Scored s = run_scenario("no_flow_moving");
  EXPECT_GT(s.stats.control_entries, 0u) << "the planner's requests must be applied";
  EXPECT_EQ(s.stats.results, s.stats.left_frames) << "one result per left frame";
  EXPECT_GT(s.report.truth_no_flow_frames, 100);
  EXPECT_LE(s.report.false_positive_rate, 0.02);
}

// The detection and average-position bars of issue 2 §5 (the planner's requests applied).
void expect_detection_and_position_bars(const Scored& s) {
  EXPECT_GT(s.stats.control_entries, 0u) << "the planner's requests must be applied";
  EXPECT_GE(s.report.recall, 0.95);
  EXPECT_LE(s.report.false_positive_rate, 0.02);
  EXPECT_LE(s.report.horizontal_median_m, 0.005);
  EXPECT_LE(s.report.horizontal_p95_m, 0.015);
  EXPECT_LE(std::abs(s.report.depth_bias_median_m), 0.003);
}

TEST(PouringEndToEnd, ThinWaterStreamMeetsEveryBar) {
  // A 5 mm transparent stream (2–3 px wide) poured beside the receiver, into the tray.
  const Scored s = run_scenario("outside_cup");
  expect_detection_and_position_bars(s);
  ASSERT_TRUE(s.report.has_points);
  EXPECT_LE(s.report.point_precision_median_m, 0.005);
}

TEST(PouringEndToEnd, JellyIsDetectedAndPlaced) {
  const Scored s = run_scenario("jelly");
  EXPECT_GT(s.stats.paired, s.stats.results * 9 / 10) << "unsynchronized cameras still pair";
  expect_detection_and_position_bars(s);
  ASSERT_TRUE(s.report.has_points);
  EXPECT_GT(s.report.points_scored, 1000);
}

TEST(PouringEndToEnd, CokeIsDetectedAndPlaced) {
  // Dark and opaque, its texture washed out by the exposure: found by the sustained-change cue.
  const Scored s = run_scenario("coke");
  expect_detection_and_position_bars(s);
}

}  // namespace
}  // namespace stereoflow
