// Plain C++ types of the stereoflow client API. They mirror the wire contract
// (proto/stereoflow/v1/*.proto, documented in docs/protocol.md) without exposing protobuf or
// ZeroMQ, so a planner needs only this library and the standard library. World frame, metres,
// CLOCK_MONOTONIC nanoseconds of the camera computer, as on the wire.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <variant>
#include <vector>

#include "stereoflow/client_export.hpp"

namespace stereoflow::client {

/// A 3-vector in metres (a position) or a unit direction, as the field says.
struct Vec3 {
  double x = 0, y = 0, z = 0;
};

/// One flow point, world frame, metres (float32 on the wire).
struct Point3f {
  float x = 0, y = 0, z = 0;
};

/// An axis-aligned pixel rectangle in a rectified image; empty when width or height is 0.
struct ImageRect {
  int x = 0, y = 0, width = 0, height = 0;
};

/// A 4x4 rigid transform, row-major, X_to = T * X_from.
using Transform4d = std::array<double, 16>;

/// The identity transform.
constexpr Transform4d identity_transform() {
  return {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
}

/// Identifies one stereo update; `flow` and `flow.summary` of one update share it.
struct FlowHeader {
  uint64_t sequence = 0;   ///< 1, 2, 3, ... without gaps; a gap means messages were lost
  int64_t t_left_ns = 0;   ///< capture time of the left frame
  int64_t t_right_ns = 0;  ///< capture time of the right frame
  int64_t t_done_ns = 0;   ///< when processing finished (same clock)
  std::string frame_id;   ///< frame of the geometric fields: "world" (depth flow: "rectified_left")
  std::string camera_id;  ///< the rig's name (config service.camera_id)
  uint64_t roi_version = 0;    ///< ROI in force for this update (0 = none set)
  uint64_t left_sequence = 0;  ///< source sequence numbers of the two frames
  uint64_t right_sequence = 0;
  uint64_t params_version = 0;  ///< version of the live tunables
  /// False when no right frame was close enough in time: then t_right_ns and right_sequence
  /// are 0 and the update has no points.
  bool paired = false;
};

/// The stream model of one update (docs/protocol.md "FlowDynamics"): a ballistic fit of the
/// points, where the stream lands, how fast it flows. World frame, metres, seconds.
struct FlowDynamics {
  std::string fit;  ///< "no_points", "too_short", "not_ballistic", "ballistic", "vertical"
  uint32_t n_points = 0, n_inliers = 0;
  double inlier_share = 0, residual_rms_m = 0, height_span_m = 0;
  Vec3 exit_point, exit_velocity;  ///< velocity of the parcel leaving now ("ballistic")
  double exit_speed_mps = 0;
  bool exit_from_spout = false;
  double horizontal_speed_mps = 0;
  Vec3 direction;
  bool landing_valid = false;  ///< the next fields up to landing_inside_opening are meaningful
  Vec3 landing_point;          ///< where the parcel leaving now crosses the landing plane
  double landing_sigma_m = 0, landing_speed_mps = 0, fall_time_s = 0;
  bool landing_extrapolated = false;
  std::string landing_plane;  ///< "opening", "height" or ""
  bool landing_inside_opening = false;
  std::string speed_source;  ///< "texture", "ballistic", "none"
  double flow_speed_mps = 0, texture_speed_ratio = 0, texture_score = 0;
  bool rate_valid = false;  ///< an estimate: circular filled section, no spreading
  double stream_diameter_m = 0, rate_m3ps = 0;
};

/// Description of the flow in one stereo update (world frame, metres).
struct FlowSummary {
  bool flow = false;                   ///< enough flow points were found
  uint32_t n_points = 0;               ///< flow points after the ROI
  uint32_t n_points_avg = 0;           ///< points used for the average
  Vec3 avg;                            ///< average flow position; meaningful when n_points_avg > 0
  std::array<double, 9> covariance{};  ///< 3x3 row-major covariance of the averaged points, m^2
  Vec3 principal_axis;                 ///< unit vector along the stream
  double width_m = 0;                  ///< 1-sigma full width across the stream
  double length_m = 0;                 ///< extent along the principal axis
  ImageRect image_extent_left;         ///< bounding box of the matches, rectified left image
  ImageRect image_extent_right;
  // Relative to the fitted receiving opening (fit_opening); meaningful when opening_fitted
  // and n_points_avg > 0.
  bool opening_fitted = false;
  Vec3 avg_rel_opening;         ///< avg - opening centre, world frame, metres
  bool inside_opening = false;  ///< avg lies above (or below) the inside of the rim
  double avg_height_above_opening_m = 0;
  FlowDynamics dynamics;  ///< the stream model, with every update
};

/// Topic "flow": one stereo update with its points.
struct FlowFrame {
  FlowHeader header;
  std::vector<Point3f> points;  ///< world frame
  FlowSummary summary;
};

/// Topic "flow.summary": the summary alone.
struct SummaryMessage {
  FlowHeader header;
  FlowSummary summary;
};

/// Where an ROI volume acts: on the image planes (stereo runs only inside the projected volume)
/// and on the 3D points (the default, paper II.D), on the image planes only, or on points only.
enum class RoiApply { kBoth, kImage, kPoints };

/// The frame an ROI volume is given in: the world, or the source container's (it then follows
/// the container's pose stream, Client::set_container_pose).
enum class RoiFrame { kWorld, kContainer };

/// A finite cone: points X with (X - apex)·axis in [0, length_m] within half_angle_deg of the
/// axis. `axis` points from the apex into the cone (the daemon normalizes it).
struct RoiCone {
  Vec3 apex;
  Vec3 axis{0, 0, -1};
  double half_angle_deg = 30.0;       ///< (0, 90)
  double length_m = 0.3;              ///< > 0
  std::optional<RoiApply> apply;      ///< where this cone acts; unset = Roi::apply
  RoiFrame frame = RoiFrame::kWorld;  ///< the frame of apex and axis
};

/// A box, axis-aligned in its frame; min < max on every axis.
struct RoiBox {
  Vec3 min;
  Vec3 max;
  std::optional<RoiApply> apply;  ///< where this box acts; unset = Roi::apply
  RoiFrame frame = RoiFrame::kWorld;
};

/// Region of interest: the union of cones and boxes minus the exclusions. The image-plane mask
/// is built from the volumes that act on images, the 3D filter from those that act on points; a
/// stage with no volume keeps everything (minus its exclusions).
struct Roi {
  std::vector<RoiCone> cones;
  std::vector<RoiBox> boxes;
  std::vector<RoiBox> exclusions;
  RoiApply apply = RoiApply::kBoth;  ///< default for volumes that do not name their own
};

/// The source container the robot pours from (SetSourceContainer), container frame, metres.
/// The daemon removes its silhouette from the image masks and its volume from the points,
/// except a short tube along the stream's predicted start below the spout (docs/protocol.md).
struct SourceContainer {
  enum class Shape { kBox, kCylinder, kPrism };
  Shape shape = Shape::kBox;
  Vec3 box_min, box_max;                       ///< kBox, min < max on every axis
  double radius_m = 0;                         ///< kCylinder, about the container's z axis
  double z_min_m = 0, z_max_m = 0;             ///< kCylinder, kPrism
  std::vector<std::array<double, 2>> polygon;  ///< kPrism: strictly convex x,y outline, 3..64
  Vec3 spout;
  std::optional<double> margin_px;      ///< unset: 3 px
  std::optional<double> margin_m;       ///< unset: 0.005 m
  std::optional<double> keep_radius_m;  ///< the keep tube's radius; unset: 0.01 m
  std::optional<double> keep_length_m;  ///< its length along the arc; unset: 0.03 m
  std::optional<Vec3>
      exit_velocity;  ///< the stream's velocity at the spout, container frame, m/s; unset: 0
};

/// Percentiles of a latency over the last status period.
struct LatencyStat {
  std::string name;
  double p50_ms = 0, p99_ms = 0, max_ms = 0;
  uint64_t count = 0;
};

/// The depth-flow pipeline's ego-motion over the last status period (EgoMotionStatus).
struct EgoMotionStatus {
  uint64_t updates = 0;            ///< depth-flow updates with flow in the period
  uint64_t odometry_updates = 0;   ///< of which odometry covered both capture times
  uint64_t refined_updates = 0;    ///< of which the image refined odometry's motion
  uint64_t estimated_updates = 0;  ///< of which the motion was estimated from the image alone
  /// Refined vs odometry over the refined updates: translation difference (m), rotation
  /// angle (deg) per frame; 0 without refined updates.
  double correction_m_p50 = 0, correction_m_p99 = 0, correction_m_max = 0;
  double correction_deg_p50 = 0, correction_deg_p99 = 0, correction_deg_max = 0;
  double last_correction_m = 0, last_correction_deg = 0;  ///< of the last update
};

/// Health of one camera.
struct CameraStatus {
  std::string side;  ///< "left" or "right"
  std::string name;  ///< device path, sequence dir, "synthetic:left"
  bool up = false;
  std::string state;  ///< "starting", "streaming", "down", "ended"
  double fps = 0;
  uint64_t frames = 0, source_drops = 0, queue_drops = 0, flow_drops = 0;
};

/// Daemon health (topic "status" and GetStatus).
struct Status {
  uint64_t sequence = 0;
  int64_t t_ns = 0;
  double uptime_s = 0;
  std::vector<CameraStatus> cameras;
  LatencyStat pair_skew;
  std::vector<LatencyStat> stages;
  LatencyStat capture_to_publish;
  double pairs_per_s = 0;
  uint64_t pairs = 0;
  uint64_t publish_drops = 0;
  double cpu_percent = 0;  ///< 100 = one core
  int64_t rss_kb = 0;
  bool paused = false;
  bool recording = false;
  std::string recording_dir;
  uint64_t roi_version = 0;
  uint64_t params_version = 0;
  uint64_t control_requests = 0;
  uint64_t control_errors = 0;
  std::string version;
  uint64_t pairs_skipped = 0;
  // Depth-flow pipeline (service.pipeline depth_flow | both); 0 / empty otherwise.
  std::string pipeline;  ///< "pouring", "depth_flow" or "both"
  uint64_t depth_flow_updates = 0;
  double depth_flow_per_s = 0;
  uint64_t depth_flow_drops = 0;  ///< pairs its queue dropped (it could not keep up)
  LatencyStat depth_flow_capture_to_publish;
  uint64_t odometry_samples = 0;  ///< StreamOdometry samples accepted since start
  std::string ego_motion_source;  ///< of the last update: "odometry", "estimated", "none"
  uint32_t objects = 0;           ///< tracked objects in the last update
  EgoMotionStatus ego_motion;     ///< odometry vs the image over the last period
  /// malloc (glibc mallinfo2, all arenas): bytes handed out and not freed (a leak grows it),
  /// and bytes held from the kernel (RSS can grow while both stay put).
  int64_t heap_in_use_kb = 0;
  int64_t heap_held_kb = 0;
};

// ---- depth flow (topics depth_flow, objects, avoidance; docs/protocol.md) ------------------
// Geometry in the rectified left camera frame at header.t_left_ns (x right, y down, z forward,
// metres); velocities relative to the static world, m/s. header.frame_id is "rectified_left"
// and header.sequence counts depth-flow updates.

/// One sample of the depth-flow grid.
struct DepthFlowSample {
  float u = 0, v = 0;            ///< pixel in the rectified left image
  float x = 0, y = 0, z = 0;     ///< position at t, m
  float vx = 0, vy = 0, vz = 0;  ///< relative velocity, m/s
  float du = 0, dv = 0;          ///< image motion t-1 -> t, px
};

/// Topic "depth_flow".
struct DepthFlowUpdate {
  FlowHeader header;
  bool has_flow = false;  ///< false on the first frame and after a gap
  double dt_s = 0;
  int grid_step_px = 0;
  int image_width = 0, image_height = 0;
  std::vector<DepthFlowSample> grid;     ///< the valid grid samples (empty when not requested)
  uint32_t n_valid = 0;                  ///< valid pixels of the dense field
  std::string ego_motion_source;         ///< "odometry", "estimated" or "none"
  std::array<double, 9> ego_rotation{};  ///< static points t-1 -> t: X_t = R X_{t-1} + t
  Vec3 ego_translation;
  bool ego_refined = false;       ///< the ego-motion is streamed odometry refined by the image
  double ego_correction_m = 0;    ///< refined vs odometry: translation difference, m
  double ego_correction_deg = 0;  ///< refined vs odometry: rotation angle between them, deg
  Transform4d t_base_rectified = identity_transform();  ///< X_base = T * X_rect
};

/// A tracked moving object (a walking person).
struct TrackedObject {
  uint32_t id = 0;              ///< stable while tracked, never reused
  Vec3 centroid;                ///< m
  Vec3 velocity;                ///< m/s, relative to the static world
  Vec3 extent_min, extent_max;  ///< m, axis-aligned box of the last matched detection
  ImageRect bbox;               ///< rectified left image
  uint32_t points = 0;
  double confidence = 0;  ///< 0..1
  uint32_t age_frames = 0;
  uint32_t misses = 0;  ///< frames coasting without a detection
  /// true once confirmed (confirm_hits consistent detections in a row; it stays so); false: a
  /// tentative track, reported from tentative_hits consistent detections without a gap.
  bool confirmed = false;
};

/// Topic "objects".
struct ObjectsMessage {
  FlowHeader header;
  std::vector<TrackedObject> objects;
  uint32_t detections = 0;  ///< moving regions in this frame before tracking
};

/// Topic "avoidance": the repulsive potential field at the robot position (paper §4.2).
struct AvoidanceMessage {
  FlowHeader header;
  Vec3 direction;        ///< unit vector to move along (zero: nothing repels)
  double magnitude = 0;  ///< 1/m
  double potential = 0;
  Vec3 gradient;  ///< 1/m, towards obstacles
  uint32_t points = 0;
  Vec3 robot_position;  ///< where it was evaluated, m
};

/// GetLatestDepthFlow: the three messages of the last depth-flow update.
struct LatestDepthFlow {
  DepthFlowUpdate depth_flow;
  ObjectsMessage objects;
  AvoidanceMessage avoidance;
};

/// Base-frame velocities, held until the next odometry sample.
struct Twist {
  Vec3 linear_mps;
  Vec3 angular_radps;
};

/// One odometry sample of the mobile base: a pose X_odom = T * X_base, or a twist.
struct OdometrySample {
  int64_t t_ns = 0;  ///< capture clock (CLOCK_MONOTONIC); later than the previous; 0 = now
  std::variant<Transform4d, Twist> motion = Twist{};
};

/// StreamOdometry reply.
struct OdometryAck {
  uint32_t accepted = 0;
  uint64_t samples_total = 0;
  int64_t last_t_ns = 0;
};

/// One runtime tunable as the daemon holds it.
struct ParamInfo {
  std::string name;  ///< e.g. "service.stereo_decimation"
  double value = 0;
  double min = 0, max = 0;
  std::string unit;
  bool integer = false;  ///< must be a whole number
  bool live = false;     ///< changeable at run time; false: needs a restart
  std::string description;
};

/// GetConfig: the effective configuration and the tunables.
struct Config {
  std::string yaml;
  std::vector<ParamInfo> params;
  uint64_t params_version = 0;
};

/// SetParams: the changed tunables and the new version.
struct ParamsUpdate {
  std::vector<ParamInfo> params;
  uint64_t params_version = 0;
};

/// Start/StopRecording.
struct RecordingState {
  bool recording = false;
  std::string dir;  ///< absolute path of the sequence directory
  uint64_t pairs_written = 0;
  uint64_t pairs_dropped = 0;
};

/// An 8-bit image, row-major, `channels` interleaved bytes per pixel (1 = gray).
struct Image {
  int width = 0, height = 0, channels = 1;
  std::vector<uint8_t> pixels;  ///< width * height * channels bytes
  bool empty() const { return width <= 0 || height <= 0 || pixels.empty(); }
};

/// FitOpening: the receiving container's rim and where to look for it (paper §III).
struct OpeningRequest {
  std::vector<Vec3> polyline;  ///< container frame (+z out of the opening), metres; empty = circle
  double circle_radius_m = 0.05;  ///< used when polyline is empty
  bool axisymmetric = false;      ///< polyline unchanged by a spin about z (circles always are)
  Transform4d t_world_container = identity_transform();  ///< initial pose
  double bound_translation_m = 0.1;                      ///< ± per world axis
  double bound_rotation_rad = 0.2;                       ///< ± rotation angle
  double bound_scale = 0.1;  ///< ± relative rim size; < 0 keeps it fixed
  double wall_m = 0;         ///< rim wall thickness, metres; 0 = estimated
  uint32_t pairs = 1;        ///< successive pairs fitted and combined (1..10)
};

/// FitOpening result. When fitted, later flow summaries are relative to this opening.
struct OpeningResult {
  bool fitted = false;
  std::string reason;  ///< why not fitted
  Transform4d t_world_container = identity_transform();
  Vec3 centre, axis;  ///< world, metres; unit axis out of the opening
  double scale = 1, quality = 0, matched_left = 0, matched_right = 0;
  uint32_t evaluations = 0;
  double fit_ms = 0;
  double margin = 1;              ///< score margin over the best competing pose (1: none)
  Vec3 competitor;                ///< that pose's centre (world, metres) when margin < 1
  double stereo_support = 0;      ///< fraction of rim points on edges in both images
  double wall_m = 0;              ///< wall used (given or estimated; 0: one edge)
  uint32_t pairs = 1, modes = 1;  ///< pairs combined; distinct candidate poses found
  double spread_centre_m = 0, spread_axis_deg = 0;  ///< disagreement between the pairs
};

/// GetSnapshot: what the paper's Fig. 3 view shows, for one stereo update.
struct Snapshot {
  FlowFrame frame;                  ///< the update the images belong to, with points
  Image left, right;                ///< rectified camera images (gray)
  Image flow_left, flow_right;      ///< rectified flow images, 0..255 (0 = no flow)
  std::array<double, 12> p_left{};  ///< rectified projection matrices, 3x4 row-major
  std::array<double, 12> p_right{};
  /// X_rectified_left = T * X_world: with p_left/p_right it projects world points and ROI
  /// outlines into the images.
  Transform4d t_rectified_world = identity_transform();
  Roi roi;                    ///< the ROI in force for this pair, every volume with its apply
  std::vector<Vec3> opening;  ///< fitted receiving opening, closed world polyline (empty: none)
  /// Depth flow (service.pipeline depth_flow | both): with depth_flow alone the result of this
  /// pair (then frame has no points and flow images are empty), with both the latest one.
  std::optional<DepthFlowUpdate> depth_flow;
  std::optional<ObjectsMessage> objects;
};

/// Error codes. The daemon's codes (Error.Code on the wire) keep their numbers; the client
/// adds its own from 100 on.
enum class ErrorCode {
  kUnspecified = 0,
  kDecode = 1,              ///< the daemon could not decode the request
  kUnknownRequest = 2,      ///< the daemon does not know the request kind
  kInvalidArgument = 3,     ///< missing field, NaN/inf, wrong count
  kOutOfRange = 4,          ///< a value outside its documented range
  kFailedPrecondition = 5,  ///< not possible in the daemon's current state
  kNotFound = 6,            ///< unknown parameter name
  kInternal = 7,            ///< the daemon failed
  kUnavailable = 8,         ///< nothing to answer with in time (e.g. no pair for a snapshot)
  kTimeout = 100,           ///< no reply within the timeout (the socket was recreated)
  kTransport = 101,         ///< ZeroMQ failed (bad endpoint, ...)
  kBadReply = 102,          ///< the reply could not be decoded or does not match the request
  kInvalidUsage = 103,      ///< the client was used wrongly (e.g. a bad argument caught locally)
};

/// Name of a code ("TIMEOUT", "OUT_OF_RANGE", ...).
STEREOFLOW_CLIENT_API const char* error_code_name(ErrorCode code);

/// A failed call: the daemon's code, message and offending field, or a client-side failure.
struct Error {
  ErrorCode code = ErrorCode::kUnspecified;
  std::string message;
  std::string field;  ///< e.g. "set_roi.cones[0].half_angle_deg"; empty when not about a field
  /// True when the daemon answered with this error (as opposed to a timeout or local failure).
  bool from_daemon() const { return static_cast<int>(code) < 100; }
  /// "OUT_OF_RANGE: <message> (field set_roi.cones[0].half_angle_deg)".
  STEREOFLOW_CLIENT_API std::string to_string() const;
};

/// The outcome of a call: a value or an Error.
template <class T>
class Result {
 public:
  Result(T value) : v_(std::move(value)) {}      // NOLINT: implicit by design
  Result(Error error) : v_(std::move(error)) {}  // NOLINT
  bool ok() const { return v_.index() == 0; }
  explicit operator bool() const { return ok(); }
  /// The value; only when ok().
  const T& value() const& { return std::get<0>(v_); }
  T& value() & { return std::get<0>(v_); }
  T&& value() && { return std::get<0>(std::move(v_)); }
  const T& operator*() const& { return value(); }
  const T* operator->() const { return &value(); }
  /// The error; only when !ok().
  const Error& error() const { return std::get<1>(v_); }

 private:
  std::variant<T, Error> v_;
};

/// The outcome of a call that returns nothing on success.
template <>
class Result<void> {
 public:
  Result() = default;
  Result(Error error) : error_(std::move(error)) {}  // NOLINT
  bool ok() const { return !error_.has_value(); }
  explicit operator bool() const { return ok(); }
  const Error& error() const { return *error_; }

 private:
  std::optional<Error> error_;
};

}  // namespace stereoflow::client
