// Conversions between the depth-flow pipeline's results and the wire messages of
// proto/stereoflow/v1/depth_flow.proto, and the validation of streamed odometry (errors name the
// field path, e.g. "stream_odometry.samples[2].t_ns").
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/depth_flow_pipeline.hpp"
#include "stereoflow/v1/control.pb.h"
#include "stereoflow/v1/depth_flow.pb.h"

namespace stereoflow {

/// The frame every depth-flow message's geometry is in.
inline constexpr const char* kRectifiedLeftFrame = "rectified_left";

/// Fields of one grid sample on the wire: FLOAT32 at offsets 0, 4, ..., stride 40.
inline constexpr int kGridFields = 10;
inline constexpr const char* kGridFieldNames[kGridFields] = {"u",  "v",  "x",  "y",  "z",
                                                             "vx", "vy", "vz", "du", "dv"};

/// The valid samples of the dense field every `step_px` pixels as a PointCloud (fields above;
/// position P_t, relative velocity, image motion t-1 -> t = the paper's (dx, dy)). Empty before
/// the first flow. Reuses `out`'s string capacity.
void depth_flow_grid_to_proto(const DepthFlowFrame& f, int step_px, v1::PointCloud& out);

/// Everything of the `depth_flow` message except the header; the grid only with `with_grid`.
void depth_flow_to_proto(const DepthFlowFrame& f, int step_px, const cv::Matx44d& T_base_rect,
                         bool with_grid, v1::DepthFlowFrame& out);
/// The reported tracks (confirmed and tentative, flagged) and the detection count (no header).
void objects_to_proto(const DepthFlowFrame& f, v1::ObjectsFrame& out);
/// The avoidance result at `robot_position_m` (no header).
void avoidance_to_proto(const AvoidanceResult& a, const cv::Vec3f& robot_position_m,
                        v1::AvoidanceMsg& out);

/// One validated odometry sample.
struct OdometryInput {
  int64_t t_ns = 0;
  bool is_pose = false;
  cv::Matx44d T_odom_base = cv::Matx44d::eye();    ///< is_pose
  cv::Vec3d v_mps{0, 0, 0}, omega_radps{0, 0, 0};  ///< !is_pose
};

/// Most samples one StreamOdometry may carry.
inline constexpr int kMaxOdometrySamples = 1024;

/// Validates a StreamOdometry: at least one and at most kMaxOdometrySamples samples, each a pose
/// (rigid, 16 finite values, translation within 1000 km) or a twist (finite, |v| <= 100 m/s,
/// |omega| <= 100 rad/s), times >= 0 (0 = `now_ns`), at most kMaxTimeAheadNs after `now_ns`
/// and each later than the one before,
/// starting after `last_t_ns` (the newest sample accepted earlier). Throws RequestError naming
/// the offending field; nothing is returned then.
std::vector<OdometryInput> odometry_from_proto(const v1::StreamOdometry& m, int64_t last_t_ns,
                                               int64_t now_ns);

}  // namespace stereoflow
