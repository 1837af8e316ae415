// The depth-flow pipeline's part of the daemon configuration: the top-level `depth_flow`
// section (matcher, flow method, consistency thresholds, ego-motion, objects, tracker,
// avoidance weights and robot position, the published grid step and the thread's queue).
// Every key is documented in docs/configuration.md; unknown keys are errors, missing keys keep
// the defaults of the core stages (daemon/core/*.hpp).
#pragma once

#include <string>

#include <yaml-cpp/yaml.h>

#include "daemon/core/depth_flow_pipeline.hpp"

namespace stereoflow {

/// What the `depth_flow` section holds.
struct DepthFlowConfig {
  /// The stages' parameters. ego_motion.T_base_rect is not configured here: the daemon sets it
  /// from the rig (base_from_rectified: calib T_world_camera is the camera's mount on the base).
  DepthFlowPipeline::Params pipeline;
  /// The `depth_flow` topic samples the per-pixel field every grid_step_px pixels (both axes).
  int grid_step_px = 16;
  /// Pairs waiting for the depth-flow thread; when full the oldest is dropped (and counted).
  int queue_depth = 2;
  /// Nice value of the depth-flow thread (0..19): with both pipelines on two cores the pouring
  /// threads keep the CPU they need and the depth-flow stage takes what is left. OpenCV's pool
  /// workers that the stage's parallel loops use keep the process's priority.
  int thread_nice = 10;
};

/// Parses the `depth_flow` section (a map, or absent: defaults). Checks ranges and the
/// combinations the stages reject (num_disparities a multiple of 16, odd block size, ...).
/// Throws InputError naming file, line and key path ("depth_flow.disparity.matcher").
DepthFlowConfig parse_depth_flow_config(const YAML::Node& section, const std::string& file);

/// Writes the section with every key (defaults filled in), for GetConfig.
void emit_depth_flow_config(YAML::Emitter& e, const DepthFlowConfig& c);

}  // namespace stereoflow
