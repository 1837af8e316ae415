// End to end on the walking-people scene: render, write the sequence with truth, run the
// depth-flow pipeline and evaluate it, with odometry and with estimated
// ego-motion, plus the static-scene false-positive check, at the pipeline's 640x480 (the
// 90-frame figures come from `stereoflow-depthflow eval`, see docs/algorithms/depth_flow.md).
// The scene is rendered anti-aliased (2x2 rays per pixel) as a lens would blur it: with one
// ray per pixel the aliased far texture makes the static scene report moving objects.
#include "daemon/tools/depth_flow_eval.hpp"

#include <filesystem>
#include <iostream>

#include <gtest/gtest.h>

#include "daemon/sim/walking_scene.hpp"

namespace stereoflow {
namespace {
namespace fs = std::filesystem;

fs::path temp_dir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() /
                     ("stereoflow_depth_flow_eval_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  return p;
}

WalkingSceneParams small_scene(int people, int frames, uint32_t seed) {
  WalkingSceneParams p;
  p.frames = frames;
  p.people = people;
  p.seed = seed;
  return p;
}

// The defaults: nothing tuned for the test.
DepthFlowEvalOptions small_options(bool odometry) {
  DepthFlowEvalOptions o;
  o.use_odometry = odometry;
  return o;
}

class DepthFlowEval : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    people_dir_ = new fs::path(temp_dir("people"));
    static_dir_ = new fs::path(temp_dir("static"));
    write_walking_sequence(WalkingScene(small_scene(3, 30, 1)), *people_dir_);
    write_walking_sequence(WalkingScene(small_scene(0, 16, 2)), *static_dir_);
  }
  static void TearDownTestSuite() {
    fs::remove_all(*people_dir_);
    fs::remove_all(*static_dir_);
    delete people_dir_;
    delete static_dir_;
  }
  static fs::path* people_dir_;
  static fs::path* static_dir_;
};
fs::path* DepthFlowEval::people_dir_ = nullptr;
fs::path* DepthFlowEval::static_dir_ = nullptr;

void expect_people_requirements(const DepthFlowEvalReport& r) {
  print_report(r, std::cout);
  const SceneFlowStats& s = r.scene_flow;
  EXPECT_EQ(r.frames, 30);
  // KITTI outlier rates on the pixels the pipeline keeps, and how many it keeps.
  EXPECT_LT(s.d1(), 0.03);
  EXPECT_LT(s.d2(), 0.03);
  EXPECT_LT(s.fl(), 0.03);
  EXPECT_LT(s.sf(), 0.05);
  EXPECT_GT(s.d1_density(), 0.7);
  EXPECT_GT(s.sf_density(), 0.6);
  EXPECT_GT(s.epe3d_m(), 0.0);
  EXPECT_LT(s.epe3d_m(), 0.15);
  // People: detected in >= 95 % of the frames where visible and moving, velocity within
  // 0.2 m/s once tracked.
  EXPECT_GT(r.person_frames, 40);
  EXPECT_GE(r.detection_rate(), 0.95);
  EXPECT_GT(r.velocity_samples, 10);
  EXPECT_LT(r.velocity_error_mean_mps, 0.2);
  EXPECT_GE(r.velocity_within_0_2, 0.9);
}

TEST_F(DepthFlowEval, PeopleWithOdometry) {
  const DepthFlowEvalReport r = evaluate_depth_flow(*people_dir_, small_options(true), nullptr);
  expect_people_requirements(r);
  EXPECT_EQ(r.ego_estimated_frames, 0);
  // The odometry fed in is the true rig motion; the image's refinement moves it by a fraction
  // of a millimetre (the rig moves 17 mm per frame).
  EXPECT_EQ(r.odometry_frames, r.ego_frames);
  EXPECT_LT(r.odometry_translation_error_m, 1e-6);
  EXPECT_GT(r.ego_refined_frames, r.ego_frames / 2);
  EXPECT_LT(r.ego_translation_error_m, 0.002);
}

TEST_F(DepthFlowEval, PeopleWithEstimatedEgoMotion) {
  const DepthFlowEvalReport r = evaluate_depth_flow(*people_dir_, small_options(false), nullptr);
  expect_people_requirements(r);
  EXPECT_EQ(r.ego_estimated_frames, r.ego_frames);
  EXPECT_GT(r.ego_frames, 25);
  // The rig moves 17 mm per frame; the estimate is within a few mm.
  EXPECT_LT(r.ego_translation_error_m, 0.004);
}

TEST_F(DepthFlowEval, StaticSceneReportsNoMovingObjects) {
  for (bool odometry : {true, false}) {
    const DepthFlowEvalReport r =
        evaluate_depth_flow(*static_dir_, small_options(odometry), nullptr);
    print_report(r, std::cout);
    EXPECT_EQ(r.person_frames, 0);
    EXPECT_GE(r.static_rate(), 0.99) << (odometry ? "odometry" : "estimated");
  }
}

// The rig shakes on its mount (0.3 px RMS per axis, pan, tilt and roll) while the base's
// odometry sees none of it: the walkers are still tracked and nothing else is, with odometry
// (refined by the image) and with estimated ego-motion.
fs::path shaking_sequence(int people, int frames, uint32_t seed) {
  const fs::path dir = temp_dir("shaking_" + std::to_string(people));
  WalkingSceneParams p = small_scene(people, frames, seed);
  p.vibration_px = 0.3;
  write_walking_sequence(WalkingScene(p), dir);
  return dir;
}

TEST(DepthFlowEvalShaking, PeopleAreStillTrackedWithTheRigShaking) {
  const fs::path dir = shaking_sequence(3, 30, 1);
  for (bool odometry : {true, false}) {
    const DepthFlowEvalReport r = evaluate_depth_flow(dir, small_options(odometry), nullptr);
    print_report(r, std::cout);
    EXPECT_GT(r.person_frames, 40);
    EXPECT_GE(r.detection_rate(), 0.95) << (odometry ? "odometry" : "estimated");
    EXPECT_GT(r.velocity_samples, 10);
    EXPECT_LT(r.velocity_error_mean_mps, 0.2) << (odometry ? "odometry" : "estimated");
    if (odometry) {
      EXPECT_GT(r.ego_refined_frames, r.ego_frames / 2);
    }
  }
  fs::remove_all(dir);
}

TEST(DepthFlowEvalShaking, StaticSceneReportsNoObjectWithTheRigShaking) {
  const fs::path dir = shaking_sequence(0, 16, 2);
  for (bool odometry : {true, false}) {
    const DepthFlowEvalReport r = evaluate_depth_flow(dir, small_options(odometry), nullptr);
    print_report(r, std::cout);
    EXPECT_GE(r.static_rate(), 0.99) << (odometry ? "odometry" : "estimated");
    EXPECT_LE(r.false_track_rate(), 0.01) << (odometry ? "odometry" : "estimated");
  }
  fs::remove_all(dir);
}

TEST(DepthFlowEvalMetrics, KittiOutlierRule) {
  const OutlierRule rule;
  EXPECT_FALSE(rule.is_outlier(2.9, 10.0));   // under 3 px
  EXPECT_FALSE(rule.is_outlier(3.5, 100.0));  // under 5 %
  EXPECT_TRUE(rule.is_outlier(3.5, 50.0));
  // bad_pixel_rate: one of three known pixels is off by 2 px, one has no estimate.
  cv::Mat truth = (cv::Mat_<float>(1, 4) << 10.f, 20.f, 30.f, 0.f);
  cv::Mat est = (cv::Mat_<float>(1, 4) << 10.5f, 22.f, -1.f, 5.f);
  double density = 0;
  EXPECT_DOUBLE_EQ(bad_pixel_rate(est, truth, 1.0, false, &density), 0.5);
  EXPECT_NEAR(density, 2.0 / 3.0, 1e-12);
  EXPECT_NEAR(bad_pixel_rate(est, truth, 1.0, true), 2.0 / 3.0, 1e-12);
}

}  // namespace
}  // namespace stereoflow
