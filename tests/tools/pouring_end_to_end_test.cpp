// End to end on generated scenes: stereoflow-sim's sequence -> the offline runner with the
// scene's control.yaml (the planner's §VI cones) -> the evaluator.
//
// Asserted here are the accuracy bars (docs/benchmarks.md) that the default pipeline reaches on
// these scenes: the false-positive rate on the no-flow scene with a moving container; every bar on
// the thin water stream poured beside the cup; detection, horizontal position and depth bias on
// jelly and on coke. NOT reached on every scenario, and therefore not asserted there
// (docs/benchmarks.md has every scenario and every bar): recall >= 0.95 on the smooth dish stream,
// the horizontal error on the shaken powder, point precision <= 5 mm on coke, jelly and powder.
// PouringEndToEndHeldOut.*: held-out family members (below).
#include <cmath>
#include <cstdlib>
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
// seed 1: the reference member; other seeds: that member of the scenario's family, its path
// and pours compressed to duration_s (0: the scenario's own) plus its approach and retreat.
Scored run_scenario(const std::string& name, uint64_t seed = 1, double duration_s = 0,
                    PlannerProtocol protocol = PlannerProtocol::kPaper) {
  const fs::path dir = fs::temp_directory_path() / ("sf_e2e_" + std::to_string(::getpid())) /
                       (name + "_" + std::to_string(seed) + "_" + to_string(protocol));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const PouringScenario scenario =
      seed == 1 ? pouring_scenario(name) : pouring_family_member(name, seed, duration_s);
  PouringWriteOptions wo;
  wo.protocol = protocol;
  write_pouring_sequence(dir / "seq", scenario, seed, wo);
  const PouringScene scene(scenario, seed);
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
  std::cout << name << " seed " << seed << ", protocol " << to_string(protocol) << "\n"
            << format_report(s.report);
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

// The detection and average-position bars (the planner's requests applied).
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

// Held-out family members (seeds 1000+, never used to choose a parameter), shortened to 2 s of
// path and pour (plus each member's approach and retreat) to fit the default suite. Asserted
// are the issue's §4 bars that these members meet; docs/benchmarks.md ("Accuracy on the
// synthetic pouring scenes") has every bar over the full-length held-out members, and says
// which are not met and why.
constexpr double kHeldOutSeconds = 2.0;

TEST(PouringEndToEndHeldOut, NoFalseFlowFromAMovingContainerUnderEveryProtocol) {
  for (const PlannerProtocol pr :
       {PlannerProtocol::kPaper, PlannerProtocol::kChord, PlannerProtocol::kContainer}) {
    const Scored s = run_scenario("no_flow_moving", 1000, kHeldOutSeconds, pr);
    EXPECT_GT(s.report.truth_no_flow_frames, 100) << to_string(pr);
    EXPECT_LE(s.report.false_positive_rate, 0.02) << to_string(pr);
  }
}

// Recall, FPR and depth bias. Not the horizontal error: compressed to 2 s, the member's path
// moves the stream about 3.5 times as fast as at full length (measured 8.7 mm median here).
TEST(PouringEndToEndHeldOut, ShortCokeMemberIsDetectedWithoutDepthBias) {
  for (const PlannerProtocol pr : {PlannerProtocol::kChord, PlannerProtocol::kContainer}) {
    const Scored s = run_scenario("coke", 1000, kHeldOutSeconds, pr);
    EXPECT_GT(s.report.position_frames, 60) << to_string(pr);
    EXPECT_GE(s.report.recall, 0.95) << to_string(pr);
    EXPECT_LE(s.report.false_positive_rate, 0.02) << to_string(pr);
    EXPECT_LE(std::abs(s.report.depth_bias_median_m), 0.003) << to_string(pr);
  }
}

// Full-length held-out members 1000-1003 under the chord and container protocols (the
// container protocol adds SetSourceContainer and the container's pose stream to the chord
// cone), each asserting the §4 bars that every one of the four meets in the held-out table of
// docs/benchmarks.md; about 30 minutes on two loaded cores, so with STEREOFLOW_EXTENDED=1 only.
struct HeldOutBars {
  const char* scenario;
  bool recall, fpr, horizontal_median, horizontal_p95, depth_bias, point_precision;
};
constexpr HeldOutBars kHeldOutBars[] = {
    // recall, FPR, horizontal median, horizontal p95, depth bias, point precision
    {"coke", false, false, true, false, true, false},
    {"jelly", true, false, true, false, false, false},
    {"outside_cup", false, true, false, false, false, false},
    {"no_flow_moving", false, true, false, false, false, false},
    {"pauses", false, false, true, false, false, false},
    // water_path, dish, powder_shake: no bar is met by all four (docs/benchmarks.md).
};

TEST(PouringEndToEndHeldOut, FullLengthMembersMeetTheirBars) {
  const char* ext = std::getenv("STEREOFLOW_EXTENDED");
  if (!ext || std::atoi(ext) == 0) GTEST_SKIP() << "set STEREOFLOW_EXTENDED=1 (about 30 minutes)";
  for (const HeldOutBars& b : kHeldOutBars)
    for (uint64_t seed = 1000; seed <= 1003; ++seed)
      for (const PlannerProtocol pr : {PlannerProtocol::kChord, PlannerProtocol::kContainer}) {
        const Scored s = run_scenario(b.scenario, seed, 0, pr);
        const std::string what =
            std::string(b.scenario) + " " + std::to_string(seed) + " " + to_string(pr);
        if (b.recall) {
          EXPECT_GE(s.report.recall, 0.95) << what;
        }
        if (b.fpr) {
          EXPECT_LE(s.report.false_positive_rate, 0.02) << what;
        }
        if (b.horizontal_median) {
          EXPECT_LE(s.report.horizontal_median_m, 0.005) << what;
        }
        if (b.horizontal_p95) {
          EXPECT_LE(s.report.horizontal_p95_m, 0.015) << what;
        }
        if (b.depth_bias) {
          EXPECT_LE(std::abs(s.report.depth_bias_median_m), 0.003) << what;
        }
        if (b.point_precision) {
          EXPECT_LE(s.report.point_precision_median_m, 0.005) << what;
        }
      }
}

}  // namespace
}  // namespace stereoflow
