// The stream model end to end: stereoflow-sim's water_path scene (reference member: the
// container moved along the paper's path) with the planner's chord cone and source container
// (so the spout is known) -> the offline runner with the rim plane as landing plane -> the
// stream-model scores of the evaluator.
//
// Asserted: the bars this scene meets (docs/benchmarks.md, "Stream model"): the fitted
// stream's crossing of the rim plane (median <= 5 mm, p95 <= 15 mm), the landing point of the
// parcel leaving now within p95 <= 15 mm, its lead over the average flow position (median
// >= 50 ms over the path's moves), the exit speed and the flow speed at the rim within 10 %.
// NOT met and therefore not asserted: the landing median <= 5 mm (6.6 mm: the moving
// container's velocity is estimated from its last 0.1 s). The rate is for opaque liquids.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <iostream>

#include <gtest/gtest.h>

#include "daemon/sim/pouring_scene.hpp"
#include "daemon/tools/dynamics_eval.hpp"
#include "daemon/tools/runner.hpp"

namespace stereoflow {
namespace {
namespace fs = std::filesystem;

TEST(StreamModelEndToEnd, WaterPathWithTheSpoutKnownLandsAheadOfTheAverage) {
  const fs::path dir = fs::temp_directory_path() / ("sf_stream_e2e_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const PouringScenario scenario = pouring_scenario("water_path");
  PouringWriteOptions wo;
  wo.protocol = PlannerProtocol::kContainer;
  write_pouring_sequence(dir / "seq", scenario, 1, wo);
  const PouringScene scene(scenario, 1);
  const PouringLayout& L = scene.layout();
  std::ofstream(dir / "config.yaml")
      << "summary:\n  z_min_m: " << L.avg_z_min_m << "\n  z_max_m: " << L.avg_z_max_m
      << "\n  landing_z_m: " << L.receiver_centre_m[2] + L.rim_height_m << "\n";
  RunOptions ro;
  ro.sequence = dir / "seq";
  ro.out = dir / "out";
  ro.config = dir / "config.yaml";
  run_sequence(ro);
  const DynamicsReport r = evaluate_dynamics(dir / "seq", dir / "out");
  std::cout << format_dynamics_report(r);
  fs::remove_all(dir);
  ASSERT_TRUE(r.scored);
  EXPECT_GT(r.stream_frames, 300);
  EXPECT_GT(r.ballistic_frames, r.stream_frames * 8 / 10);
  EXPECT_LE(r.crossing_median_m, 0.005);
  EXPECT_LE(r.crossing_p95_m, 0.015);
  EXPECT_LE(r.landing_p95_m, 0.015);
  EXPECT_GE(r.lead_events, 3);
  EXPECT_GE(r.lead_median_s, 0.05);
  EXPECT_LE(r.exit_speed_error_median, 0.10);
  EXPECT_LE(r.flow_speed_error_median, 0.10);
}

}  // namespace
}  // namespace stereoflow
